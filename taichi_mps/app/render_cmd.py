"""``python -m taichi_mps render RUN_DIR`` and ``python -m taichi_mps plot RUN_DIR``: re-render
a run from its ParaView snapshots, or plot its probes."""
import argparse
import json
import os
import shutil
import sys

import numpy as np

from .. import backend
from ..errors import RenderError, UsageError
from ..io.probes_csv import CSVError
from ..io.vtk import VTKError, read_pvd, read_vtp
from ..render import RENDERERS, FrameRenderer, tank_boxes
from ..render.colors import FIELDS as COLOR_FIELDS
from ..render.plots import NotARun, PlotsUnavailable, plot_run
from ..render.view import Camera3D
from ..scene.schema import scene_from_dict
from .args import Parser, backend_args


def _camera_arg(text):
    try:
        v = [float(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError("expected px,py,pz,lx,ly,lz[,fov]")
    if len(v) not in (6, 7):
        raise argparse.ArgumentTypeError("expected px,py,pz,lx,ly,lz[,fov]")
    return Camera3D(np.array(v[:3]), np.array(v[3:6]), np.array([0.0, 0.0, 1.0]), v[6] if len(v) == 7 else 40.0)


def _range_arg(text):
    try:
        lo, hi = (float(s) for s in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError("expected MIN,MAX")
    if not lo < hi:
        raise argparse.ArgumentTypeError("expected MIN < MAX")
    return [lo, hi]


def snapshots(run_dir):

    pvd = os.path.join(run_dir, "particles", "particles.pvd")
    if not os.path.isfile(pvd):
        raise RenderError(f"{run_dir}: no particles/particles.pvd (run with run.snapshot_interval > 0)")
    try:
        for t, path in read_pvd(pvd):
            yield t, read_vtp(path)
    except VTKError as exc:
        raise RenderError(str(exc)) from None


def _snap_from_vtp(d, dim):
    return {"x": d["Points"][:, :dim].astype(np.float64), "v": d["velocity"][:, :dim].astype(np.float64),
            "p": d["pressure"].astype(np.float64), "n": d["number_density"].astype(np.float64),
            "kind": d["kind"].astype(np.int32)}


def cmd_render(argv):
    p = Parser(prog="python -m taichi_mps render", description="Re-render a run from its snapshots.")
    p.add_argument("run_dir", help="a run's output folder (with particles/particles.pvd)")
    p.add_argument("--color-by", choices=COLOR_FIELDS, help="particle colour (default the scene's render.color_by)")
    p.add_argument("--range", type=_range_arg, metavar="MIN,MAX", help="colour-bar range (default automatic)")
    p.add_argument("--camera", type=_camera_arg, metavar="PX,PY,PZ,LX,LY,LZ[,FOV]",
                   help="3D only: camera position, look-at point and field of view in degrees")
    p.add_argument("--renderer", choices=RENDERERS, default="auto",
                   help="frame renderer (default: GGUI where Vulkan works, else raster)")
    p.add_argument("--video", choices=("mp4", "gif", "none"), default=None,
                   help="video format (default the scene's render.video)")
    backend_args(p)
    a = p.parse_args(argv)
    summ = os.path.join(a.run_dir, "summary.json")
    if not os.path.isfile(summ):
        raise RenderError(f"{a.run_dir}: no summary.json (not a run folder)")
    try:
        with open(summ) as fh:
            config = json.load(fh)["config"]
    except (ValueError, KeyError, TypeError) as exc:
        raise RenderError(f"{summ}: not a run summary ({type(exc).__name__}: {exc})") from None
    scene = scene_from_dict(config, summ)
    if a.camera is not None and scene.particles.dim == 2:
        raise UsageError(f"--camera: {a.run_dir} is a 2D run (its view is fitted to the particles); "
                         f"--camera is for 3D runs")
    snaps = list(snapshots(a.run_dir))
    if not snaps:
        raise RenderError(f"{a.run_dir}: the snapshot series is empty")
    backend.init(arch=a.arch, precision=a.precision)
    # the renderer first (it may fail: no Vulkan); new frames go beside the old ones and
    # replace them only once they are all written
    fr = FrameRenderer(scene.render, scene.particles.dim, scene.particles.l0, a.run_dir,
                       max(len(d["kind"]) for _, d in snaps), which=a.renderer, title=scene.name,
                       color_by=a.color_by, vrange=a.range, camera=a.camera,
                       video=a.video or scene.render.video, cutaway=tank_boxes(scene))
    # new frames and video are made beside the old ones and swapped in together, only
    # once both are complete: a stop or a failing encoder keeps the old pair
    final, video = fr.frames_dir, fr.video_path()
    tag = f".new-{os.getpid()}"
    fr.frames_dir = final + tag
    new_video = None if video is None else video + tag + os.path.splitext(video)[1]
    shutil.rmtree(fr.frames_dir, ignore_errors=True)
    try:
        for k, (t, d) in enumerate(snaps):
            fr.frame(_snap_from_vtp(d, scene.particles.dim), t, k)
        out = fr.finish(new_video)
    except BaseException:
        shutil.rmtree(fr.frames_dir, ignore_errors=True)
        if new_video and os.path.exists(new_video):
            os.remove(new_video)
        raise
    old = final + f".old-{os.getpid()}"
    if os.path.isdir(final):
        os.replace(final, old)
    os.replace(fr.frames_dir, final)
    if out:
        os.replace(out, video)
        out = video
    shutil.rmtree(old, ignore_errors=True)
    fr.frames_dir = final
    print(f"{len(snaps)} frames ({fr.name}) in {fr.frames_dir}" + (f", video {out}" if out else ""), file=sys.stderr)
    return 0


def cmd_plot(argv):
    p = Parser(prog="python -m taichi_mps plot", description="Plot a run's probes.")
    p.add_argument("run_dir", help="a run's output folder (with probes.csv)")
    a = p.parse_args(argv)
    try:
        files = plot_run(a.run_dir)
    except (PlotsUnavailable, FileNotFoundError, CSVError, NotARun) as exc:
        raise RenderError(str(exc)) from None
    print(f"{len(files)} plots in {os.path.join(a.run_dir, 'plots')}", file=sys.stderr)
    return 0


COMMANDS = {"render": cmd_render, "plot": cmd_plot}
