"""The package's architecture: layers with one direction of dependency, no cycles, every
package shipped (scenes included), the settings declared once."""
import ast
import dataclasses
import os
import subprocess
import sys
import zipfile

import pytest
from helpers import ROOT

PKG = ROOT / "taichi_mps"

# bottom to top: a module may import its own layer and the layers below it, never above
LAYERS = [
    ("core", ("taichi_mps.backend", "taichi_mps.errors", "taichi_mps.options", "taichi_mps.state",
              "taichi_mps._version")),
    ("mps", ("taichi_mps.mps",)),
    ("search", ("taichi_mps.search",)),
    ("linalg", ("taichi_mps.linalg",)),
    ("solver", ("taichi_mps.solver",)),
    ("io", ("taichi_mps.io",)),
    ("render", ("taichi_mps.render",)),
    ("scene", ("taichi_mps.scene", "taichi_mps.scenes")),
    ("validate", ("taichi_mps.validate",)),
    ("app", ("taichi_mps.app",)),
    ("package", ("taichi_mps.__init__", "taichi_mps.__main__", "taichi_mps")),
]


def layer_of(module: str) -> int:
    for rank, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if module == p or module.startswith(p + "."):
                return rank
    raise AssertionError(f"{module} belongs to no layer")


def modules():
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts)
        out[name] = path
    return out


def imports_of(name, path):
    """Every taichi_mps module ``name`` imports, at any depth of the file (function-level
    imports too), resolved to absolute names."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name.rsplit(".", 1)[0]  # the package a relative import starts from
    found = set()
    all_mods = modules()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("taichi_mps")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("taichi_mps"):
                continue
            for a in node.names:  # "from . import x" may import a submodule
                sub = f"{mod}.{a.name}"
                found.add(sub if sub in all_mods or f"{sub}.__init__" in all_mods else mod)
    return {m[: -len(".__init__")] if m.endswith(".__init__") else m for m in found}


def _norm(name):
    return name[: -len(".__init__")] if name.endswith(".__init__") else name


def test_every_import_points_down_or_sideways():
    upward = []
    for name, path in modules().items():
        here = layer_of(_norm(name))
        for dep in imports_of(name, path):
            if layer_of(dep) > here:
                upward.append(f"{_norm(name)} ({LAYERS[here][0]}) imports {dep} ({LAYERS[layer_of(dep)][0]})")
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_no_import_cycles():
    graph = {_norm(n): {d for d in imports_of(n, p) if d != _norm(n)} for n, p in modules().items()}
    # a package's __init__ importing its own submodules is not a cycle of the layers' kind
    state, cycles = {}, []

    def visit(n, stack):
        state[n] = 1
        for d in graph.get(n, ()):
            if d.startswith(n + "."):
                continue
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack + [d])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert not cycles, cycles


def test_the_layer_rule_catches_an_upward_import():
    # the checker itself: a solver module importing the app would be reported
    assert layer_of("taichi_mps.app.cli") > layer_of("taichi_mps.solver.step")
    assert layer_of("taichi_mps.search.grid") > layer_of("taichi_mps.mps.operators")


@pytest.mark.parametrize("layer", [name for name, _ in LAYERS if name != "package"])
def test_each_layer_imports_alone(layer):
    """Importing a layer in a fresh interpreter pulls in nothing above it."""
    prefixes = dict(LAYERS)[layer]
    mods = [_norm(n) for n in modules() if any(_norm(n) == p or _norm(n).startswith(p + ".") for p in prefixes)
            and not n.endswith("__main__")]
    code = ("import sys, importlib\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            "print('MODULES', ' '.join(sorted(k for k in sys.modules if k.startswith('taichi_mps'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(ROOT),
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    rank = [n for n, _ in LAYERS].index(layer)
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("MODULES"))
    loaded = [m for m in line.split()[1:] if m != "taichi_mps"]
    above = [m for m in loaded if layer_of(m) > rank]
    assert not above, above


def test_pyproject_lists_every_package():
    import re

    text = (ROOT / "pyproject.toml").read_text()
    listed = set(re.findall(r'"(taichi_mps[\w.]*)"', text.split("packages = [", 1)[1].split("]", 1)[0]))
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in PKG.rglob("__init__.py")}
    assert on_disk | {"taichi_mps.scenes"} == listed


def test_solver_params_are_the_declared_settings():
    from taichi_mps.options import declared
    from taichi_mps.solver.params import SolverParams
    from taichi_mps.solver.settings import Numerics, Physics

    want = {"dim", "l0"} | {f.metadata.get("param") or n for sec in (Physics, Numerics)
                            for n, f in declared(sec).items()}
    assert {f.name for f in dataclasses.fields(SolverParams)} == want
    for sec in (Physics, Numerics):
        for n, f in declared(sec).items():
            if f.default is not None:
                assert getattr(SolverParams(dim=2, l0=0.01), f.metadata.get("param") or n) == f.default, n


def test_solver_params_check_like_the_scene():
    from taichi_mps.errors import SettingError
    from taichi_mps.solver.params import SolverParams

    with pytest.raises(SettingError, match=r"numerics.ssor_omega = 2.0: expected a number > 0.0 and < 2.0"):
        SolverParams(dim=2, l0=0.01, ssor_omega=2.0)
    with pytest.raises(SettingError, match="needs numerics.pair_weights = true"):
        SolverParams(dim=2, l0=0.01, preconditioner="twolevel", pair_weights=False)


def test_scene_readme_tables_are_current():
    from taichi_mps.scene import docs

    text = (ROOT / "scenes" / "README.md").read_text(encoding="utf-8")
    assert docs.render_readme(text) == text, "run: python -m taichi_mps.scene.docs"


def test_wheel_ships_the_scenes_and_runs_one_from_elsewhere(tmp_path):
    """A non-editable install (the wheel, unpacked) finds its shipped scenes by name from a
    directory that has no scenes/ folder."""
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = wheels.glob("taichi_mps-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for scene in ("dam_break_2d", "hydrostatic_2d", "hydrostatic_3d", "lobovsky_2014", "dam_break_3d"):
        assert f"taichi_mps/scenes/{scene}.toml" in names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("TAICHI_MPS_SCENES", "PYTHONPATH")}
    env["PYTHONPATH"] = str(site)
    where = subprocess.run([sys.executable, "-c", "import taichi_mps, taichi_mps.scenes as s; "
                            "print('PATH', taichi_mps.__file__); print('PATH', list(s.__path__)[0])"],
                           capture_output=True, text=True, cwd=str(work), env=env, timeout=120)
    assert where.returncode == 0, where.stderr
    paths = [ln.split(" ", 1)[1] for ln in where.stdout.splitlines() if ln.startswith("PATH ")]
    assert len(paths) == 2 and all(p.startswith(str(site)) for p in paths), where.stdout
    run = subprocess.run([sys.executable, "-m", "taichi_mps", "hydrostatic_2d", "--end-time", "0.004",
                          "--no-render", "--quiet", "--out", str(work / "run")],
                         capture_output=True, text=True, cwd=str(work), env=env, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (work / "run" / "summary.json").is_file()
