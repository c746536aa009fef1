"""Frames, videos and plots of a run, headless.

* :class:`FrameRenderer` turns particle snapshots into annotated PNG frames
  (``frames/frame_00000.png``) and, at the end, ``video.mp4`` (H.264, yuv420p) or a GIF.
* Two drawers: :class:`~.ggui.GGUIRenderer` (Taichi GGUI, needs Vulkan) and
  :class:`~.raster.RasterRenderer` (Taichi splatting kernels, runs anywhere).
* ``python -m taichi_mps render RUN_DIR`` (:mod:`taichi_mps.app.render_cmd`) re-renders a
  run from its snapshots; ``python -m taichi_mps plot RUN_DIR`` plots its probes.

Rendering reads snapshots (numpy dicts) only, never the solver.
"""
import os
import sys

import numpy as np

from ..state import FLUID
from .annotate import annotate
from .colors import particle_colors
from .view import Camera3D, View2D
from . import video as _video

from ..errors import RenderError

RENDERERS = ("auto", "ggui", "raster")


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

    def video_path(self):
        return None if self.video == "none" else os.path.join(
            self.out, "video." + ("gif" if self.video == "gif" else "mp4"))

    def finish(self, path=None):
        """Encode the frames to the video (at ``path``, default :meth:`video_path`)."""
        if self.video == "none":
            return None
        frames = _video.frame_files(self.frames_dir)
        return _video.encode(frames, path or self.video_path(), fps=self.cfg.fps)


def make_renderer(scene, out_dir, which, capacity):
    if scene.render.frame_interval <= 0:
        return None
    return FrameRenderer(scene.render, scene.particles.dim, scene.particles.l0, out_dir, capacity,
                         which=which, title=scene.name, video=scene.render.video, cutaway=tank_boxes(scene))


def tank_boxes(scene):
    return [(w.lo, w.hi) for w in scene.wall if w.type == "tank"]
