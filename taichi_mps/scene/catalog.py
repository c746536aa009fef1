"""The shipped scenes, found by name.

They are the ``*.toml`` files of the repository's ``scenes/`` folder, installed as the
package data of ``taichi_mps.scenes`` (``pyproject.toml`` maps that package onto the
folder), so ``pip install .`` or a wheel has them as well as an editable install.
``TAICHI_MPS_SCENES`` points the lookup at another folder.
"""
import os
from pathlib import Path

from ..errors import SceneError

DEFAULT_SCENE = "dam_break_2d"


def scenes_dir() -> Path:
    env = os.environ.get("TAICHI_MPS_SCENES")
    if env:
        return Path(env)
    try:
        import taichi_mps.scenes as pkg  # package data (installed, editable or wheel)

        return Path(next(iter(pkg.__path__)))
    except ImportError:
        # a source checkout on sys.path without an install: the folder beside the package
        return Path(__file__).resolve().parent.parent.parent / "scenes"


def shipped_scenes():
    d = scenes_dir()
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


def resolve_scene(name: str) -> str:
    """A path to a scene file, or the name of a shipped scene."""
    if os.path.isfile(name):
        return name
    if os.path.isdir(name):
        raise SceneError(f"scene '{name}' is a directory, not a scene file")
    if os.path.exists(name) or os.path.islink(name):
        raise SceneError(f"scene '{name}' is not a regular file (a device, a pipe or a broken link)")
    cand = scenes_dir() / (name if name.endswith(".toml") else name + ".toml")
    if cand.is_file():
        return str(cand)
    raise SceneError(f"scene '{name}': no such file and no shipped scene of that name "
                     f"(shipped: {', '.join(shipped_scenes()) or 'none found'})")
