"""Headless GGUI renderer (Taichi's Vulkan rasteriser): 2D canvas circles, 3D shaded spheres.

Needs a Vulkan driver: NVIDIA machines bring theirs; a CPU-only Linux machine gets one from
the apt package ``mesa-vulkan-drivers`` (lavapipe).  Particles that are not drawn are moved
off-screen, so the fields keep one size for the whole run.
"""
import numpy as np
import taichi as ti

from .. import backend
from .colors import BACKGROUND_RGB

_VULKAN_HINT = ("GGUI needs Vulkan; on a CPU-only Linux machine install it with "
                "'apt-get install mesa-vulkan-drivers'")


class VulkanUnavailable(RuntimeError):
    pass


# Taichi 1.7 crashes at exit when two GGUI windows were alive at once (measured here), so a
# process holds one: making a renderer closes the previous one.
_live = []


def close_live_window():
    while _live:
        _live.pop().close()


def ggui_available() -> bool:
    try:
        return bool(ti._lib.core.with_vulkan())
    except Exception:
        return False


@ti.data_oriented
class GGUIRenderer(backend.FieldOwner):
    name = "ggui"

    def __init__(self, width: int, height: int, capacity: int, dim: int):
        self.width = int(width)
        self.height = int(height)
        self.capacity = int(capacity)
        self.dim = dim
        close_live_window()
        backend.on_reset(close_live_window)
        try:
            self.window = ti.ui.Window("taichi_mps", (self.width, self.height), show_window=False, vsync=False)
        except Exception as exc:  # RuntimeError: Vulkan must be available for GGUI
            raise VulkanUnavailable(f"{_VULKAN_HINT} ({exc})") from None
        self.canvas = self.window.get_canvas()
        fb = self._open_fields()
        pd = 2 if dim == 2 else 3
        vt = backend.dtype_for("vertex")
        self.pos = [ti.Vector.field(pd, vt) for _ in range(2)]
        self.col = [ti.Vector.field(3, vt) for _ in range(2)]
        for f in self.pos + self.col:
            fb.dense(ti.i, self.capacity).place(f)
        self._close_fields()
        if dim == 3:
            self.scene = self.window.get_scene()
            self.camera = ti.ui.Camera()
        _live.append(self)

    def close(self):
        """Destroy the window and free the fields; the renderer cannot draw afterwards."""
        if getattr(self, "window", None) is not None:
            self.window.destroy()
            self.window = None
        self.release()

    def _quiet(self):
        # Taichi's own GGUI staging kernel assigns an f64 literal to its f32 vertex buffer
        # when the simulation runs in f64 and warns once; nothing of ours to fix.
        ti.set_logging_level(ti.ERROR)

    def _loud(self):
        ti.set_logging_level(ti.WARN)

    def _image(self):
        img = self.window.get_image_buffer_as_numpy()  # (W, H, 4) float, origin bottom-left
        return (np.clip(img[..., :3].transpose(1, 0, 2)[::-1], 0, 1) * 255 + 0.5).astype(np.uint8)

    def _fill(self, k, pts, rgb, away):
        n = len(pts)
        p = np.tile(np.asarray(away, np.float32), (self.capacity, 1))
        c = np.zeros((self.capacity, 3), np.float32)
        p[:n] = pts
        c[:n] = rgb
        self.pos[k].from_numpy(p)
        self.col[k].from_numpy(c)

    def draw2d(self, view, x, rgb, layer, radius_world):
        px = view.to_pixels(x) / np.array([self.width, self.height])
        r = radius_world * view.scale / self.height
        self.canvas.set_background_color(BACKGROUND_RGB)
        self._quiet()
        try:
            for k in (0, 1):  # walls first, fluid on top
                sel = layer == k
                self._fill(k, px[sel], rgb[sel], (-10.0, -10.0))
                self.canvas.circles(self.pos[k], radius=r, per_vertex_color=self.col[k])
            return self._image()
        finally:
            self._loud()

    def draw3d(self, camera, x, rgb, radius_world):
        cam = self.camera
        cam.position(*camera.position)
        cam.lookat(*camera.lookat)
        cam.up(*camera.up)
        cam.fov(camera.fov)
        self.canvas.set_background_color(BACKGROUND_RGB)
        self.scene.set_camera(cam)
        self.scene.ambient_light((0.38, 0.38, 0.38))
        r_, u_, f_ = camera.basis()
        self.scene.point_light(pos=tuple(camera.position + 2.0 * u_ - 1.5 * r_), color=(0.75, 0.75, 0.75))
        behind = camera.position - f_ * 1e6
        self._fill(0, x, rgb, behind)
        self._quiet()
        try:
            self.scene.particles(self.pos[0], radius=radius_world, per_vertex_color=self.col[0])
            self.canvas.scene(self.scene)
            return self._image()
        finally:
            self._loud()
