"""Frames, videos and plots of a run, headless.

* :class:`FrameRenderer` turns particle snapshots into annotated PNG frames
  (``frames/frame_00000.png``) and, at the end, ``video.mp4`` (H.264, yuv420p) or a GIF.
* Two drawers: :class:`~.ggui.GGUIRenderer` (Taichi GGUI, needs Vulkan) and
  :class:`~.raster.RasterRenderer` (Taichi splatting kernels, runs anywhere).
* ``python -m taichi_mps render RUN_DIR`` re-renders a run from its snapshots;
  ``python -m taichi_mps plot RUN_DIR`` plots its probes.

Rendering reads snapshots (numpy dicts) only, never the solver.
"""
import argparse
import json
import os
import shutil
import sys

import numpy as np

from ..state import FLUID
from .annotate import annotate
from .colors import particle_colors
from .view import Camera3D, View2D
from . import video as _video

RENDERERS = ("auto", "ggui", "raster")


class RenderError(Exception):
    """A renderer that cannot be had (e.g. GGUI forced without Vulkan); exit status 2."""


def make_drawer(which, width, height, capacity, dim, warn=sys.stderr):
    from .ggui import GGUIRenderer, VulkanUnavailable
    from .raster import RasterRenderer

    if which not in RENDERERS:
        raise RenderError(f"--renderer {which}: expected one of {', '.join(RENDERERS)}")
    if which in ("auto", "ggui"):
        try:
            return GGUIRenderer(width, height, capacity, dim)
        except VulkanUnavailable as exc:
            if which == "ggui":
                raise RenderError(f"--renderer ggui: {exc}") from None
            if warn is not None:
                print("warning: no Vulkan, rendering with the raster fallback; "
                      "'apt-get install mesa-vulkan-drivers' enables GGUI", file=warn)
    return RasterRenderer(width, height, capacity)


class FrameRenderer:
    def __init__(self, render_cfg, dim, l0, out_dir, capacity, which="auto", title="",
                 color_by=None, vrange=None, camera=None, video="mp4", cutaway=()):
        self.cfg = render_cfg
        self.dim = dim
        self.l0 = l0
        self.out = out_dir
        self.title = title
        self.color_by = color_by or render_cfg.color_by
        self.vrange = vrange if vrange is not None else render_cfg.range
        self.camera = camera if camera is not None else (
            Camera3D.from_config(render_cfg.camera) if render_cfg.camera else None)
        self.video = video
        self.cutaway = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in cutaway]
        w, h = render_cfg.width, render_cfg.height
        self.drawer = make_drawer(which, w, h, capacity, dim)
        self.name = self.drawer.name
        self.view = None
        self.count = 0
        self.frames_dir = os.path.join(out_dir, "frames")

    def _frame_view(self, snap, visible):
        x = snap["x"][visible]
        lo, hi = x.min(0) - self.l0, x.max(0) + self.l0
        if self.dim == 2:
            self.view = View2D.fit(lo, hi, self.cfg.width, self.cfg.height)
        elif self.camera is None:
            self.camera = Camera3D.frame_box(lo, hi)
        self.view = self.view or True

    def _cut(self, snap, visible):
        """3D: hide the wall slabs of each tank that face the camera (a cutaway view)."""
        if self.dim != 3 or not self.cutaway:
            return visible
        x = snap["x"]
        solid = snap["kind"] != FLUID
        hide = np.zeros(len(x), bool)
        cam = self.camera.position
        for lo, hi in self.cutaway:
            for k in range(3):
                if cam[k] > hi[k]:
                    hide |= solid & (x[:, k] > hi[k])
                elif cam[k] < lo[k]:
                    hide |= solid & (x[:, k] < lo[k])
        return visible & ~hide

    def image(self, snap, t):
        visible, rgb, vr = particle_colors(snap, self.color_by, self.vrange, self.cfg.show_dummy)
        if self.view is None:
            self._frame_view(snap, visible)
        visible = self._cut(snap, visible)
        x = snap["x"][visible][:, : self.dim]
        col = rgb[visible]
        if self.dim == 2:
            layer = (snap["kind"][visible] == FLUID).astype(np.int32)
            img = self.drawer.draw2d(self.view, x, col, layer, 0.5 * self.l0)
        else:
            img = self.drawer.draw3d(self.camera, x, col, 0.5 * self.l0)
        return annotate(img, t, self.title, self.color_by, vr)

    def frame(self, snap, t, index=None):
        index = self.count if index is None else index
        img = self.image(snap, t)
        _video.write_png(os.path.join(self.frames_dir, f"frame_{index:05d}.png"), img)
        self.count = index + 1
        return img

    def finish(self):
        if self.video == "none":
            return None
        frames = _video.frame_files(self.frames_dir)
        ext = "gif" if self.video == "gif" else "mp4"
        return _video.encode(frames, os.path.join(self.out, f"video.{ext}"), fps=self.cfg.fps)


def make_renderer(scene, out_dir, which, capacity):
    if scene.render.frame_interval <= 0:
        return None
    return FrameRenderer(scene.render, scene.particles.dim, scene.particles.l0, out_dir, capacity,
                         which=which, title=scene.name, video=scene.render.video, cutaway=tank_boxes(scene))


def tank_boxes(scene):
    return [(w.lo, w.hi) for w in scene.wall if w.type == "tank"]


# ---- subcommands ------------------------------------------------------------------------------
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
    from ..io.vtk import read_pvd, read_vtp

    pvd = os.path.join(run_dir, "particles", "particles.pvd")
    if not os.path.isfile(pvd):
        raise RenderError(f"{run_dir}: no particles/particles.pvd (run with run.snapshot_interval > 0)")
    for t, path in read_pvd(pvd):
        d = read_vtp(path)
        yield t, d


def _snap_from_vtp(d, dim):
    return {"x": d["Points"][:, :dim].astype(np.float64), "v": d["velocity"][:, :dim].astype(np.float64),
            "p": d["pressure"].astype(np.float64), "n": d["number_density"].astype(np.float64),
            "kind": d["kind"].astype(np.int32)}


def cmd_render(argv):
    from ..cli import _Parser, _backend_args
    from ..config import scene_from_dict
    from .. import backend

    p = _Parser(prog="python -m taichi_mps render", description="Re-render a run from its snapshots.")
    p.add_argument("run_dir")
    p.add_argument("--color-by", choices=("pressure", "speed", "number_density", "kind"))
    p.add_argument("--range", type=_range_arg, metavar="MIN,MAX")
    p.add_argument("--camera", type=_camera_arg, metavar="PX,PY,PZ,LX,LY,LZ[,FOV]")
    p.add_argument("--renderer", choices=RENDERERS, default="auto")
    p.add_argument("--video", choices=("mp4", "gif", "none"), default=None)
    _backend_args(p)
    a = p.parse_args(argv)
    summ = os.path.join(a.run_dir, "summary.json")
    if not os.path.isfile(summ):
        raise RenderError(f"{a.run_dir}: no summary.json (not a run folder)")
    with open(summ) as fh:
        scene = scene_from_dict(json.load(fh)["config"], summ)
    snaps = list(snapshots(a.run_dir))
    if not snaps:
        raise RenderError(f"{a.run_dir}: the snapshot series is empty")
    backend.init(arch=a.arch, precision=a.precision)
    shutil.rmtree(os.path.join(a.run_dir, "frames"), ignore_errors=True)
    fr = FrameRenderer(scene.render, scene.particles.dim, scene.particles.l0, a.run_dir,
                       max(len(d["kind"]) for _, d in snaps), which=a.renderer, title=scene.name,
                       color_by=a.color_by, vrange=a.range, camera=a.camera,
                       video=a.video or scene.render.video, cutaway=tank_boxes(scene))
    for k, (t, d) in enumerate(snaps):
        fr.frame(_snap_from_vtp(d, scene.particles.dim), t, k)
    out = fr.finish()
    print(f"{len(snaps)} frames ({fr.name}) in {fr.frames_dir}" + (f", video {out}" if out else ""), file=sys.stderr)
    return 0


def cmd_plot(argv):
    from ..cli import _Parser
    from .plots import PlotsUnavailable, plot_run

    p = _Parser(prog="python -m taichi_mps plot", description="Plot a run's probes.")
    p.add_argument("run_dir")
    a = p.parse_args(argv)
    try:
        files = plot_run(a.run_dir)
    except (PlotsUnavailable, FileNotFoundError) as exc:
        raise RenderError(str(exc)) from None
    print(f"{len(files)} plots in {os.path.join(a.run_dir, 'plots')}", file=sys.stderr)
    return 0


def main(cmd, argv):
    return {"render": cmd_render, "plot": cmd_plot}[cmd](argv)
