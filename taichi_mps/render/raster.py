"""Vulkan-free fallback renderer: particle splatting written as Taichi kernels.

2D: every particle is a disc of diameter l0; each pixel keeps the particle with the highest
key ``layer * N + id`` (atomic max), so fluid is drawn over walls and the image is the same
run after run.  3D: particles are projected on the host (numpy), splatted as discs of the
projected sphere radius with a z-buffer holding ``depth << 32 | id`` (64-bit atomic min),
and shaded as sphere impostors (Lambert + ambient + a little specular).  Runs on the CPU
backend at tens of milliseconds a frame.
"""
import math

import numpy as np
import taichi as ti

from .. import backend
from .colors import BACKGROUND_RGB


@ti.data_oriented
class RasterRenderer(backend.FieldOwner):
    name = "raster"

    def __init__(self, width: int, height: int, capacity: int):
        self.width = int(width)
        self.height = int(height)
        self.capacity = int(capacity)
        fb = self._open_fields()
        self.key = ti.field(ti.i64)
        self.rgb = ti.Vector.field(3, float)
        fb.dense(ti.ij, (self.height, self.width)).place(self.key, self.rgb)
        self.centre = ti.Vector.field(2, float)
        self.radius = ti.field(float)
        self.depth = ti.field(ti.i64)
        self.color = ti.Vector.field(3, float)
        self.layer = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.centre, self.radius, self.depth, self.color, self.layer)
        self._close_fields()

    @ti.kernel
    def _clear(self, empty: ti.i64):
        for i, j in self.key:
            self.key[i, j] = empty

    @ti.kernel
    def _splat(self, n: ti.i32, nearest_wins: ti.template()):
        for p in range(n):
            c = self.centre[p]
            r = self.radius[p]
            x0 = ti.max(0, ti.cast(ti.floor(c[0] - r), ti.i32))
            x1 = ti.min(self.width - 1, ti.cast(ti.ceil(c[0] + r), ti.i32))
            y0 = ti.max(0, ti.cast(ti.floor(c[1] - r), ti.i32))
            y1 = ti.min(self.height - 1, ti.cast(ti.ceil(c[1] + r), ti.i32))
            for px, py in ti.ndrange((x0, x1 + 1), (y0, y1 + 1)):
                dx = px + 0.5 - c[0]
                dy = py + 0.5 - c[1]
                if dx * dx + dy * dy <= r * r:
                    if ti.static(nearest_wins):
                        ti.atomic_min(self.key[py, px], (self.depth[p] << 32) | ti.cast(p, ti.i64))
                    else:
                        ti.atomic_max(self.key[py, px], ti.cast(self.layer[p], ti.i64) * n + p)

    @ti.kernel
    def _resolve(self, n: ti.i32, shaded: ti.template(), bg: ti.types.vector(3, float)):
        for py, px in self.rgb:
            k = self.key[py, px]
            col = bg
            if ti.static(shaded):
                if k != ti.i64(0x7FFFFFFFFFFFFFFF):
                    p = ti.cast(k & ti.i64(0xFFFFFFFF), ti.i32)
                    r = self.radius[p]
                    dx = (px + 0.5 - self.centre[p][0]) / r
                    dy = (py + 0.5 - self.centre[p][1]) / r
                    nz = ti.sqrt(ti.max(0.0, 1.0 - dx * dx - dy * dy))
                    nrm = ti.Vector([dx, dy, nz])
                    light = ti.Vector([-0.45, 0.6, 0.66]).normalized()
                    lam = ti.max(0.0, nrm.dot(light))
                    half = (light + ti.Vector([0.0, 0.0, 1.0])).normalized()
                    spec = ti.max(0.0, nrm.dot(half)) ** 24
                    col = self.color[p] * (0.38 + 0.62 * lam) + 0.18 * spec
            else:
                if k >= 0:
                    col = self.color[ti.cast(k % n, ti.i32)]
            self.rgb[py, px] = ti.min(col, 1.0)

    def _finish_image(self):
        img = self.rgb.to_numpy()[::-1]  # origin bottom-left -> top-left
        return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)

    def _upload(self, centres, radii, rgb, extra_name, extra):
        n = len(centres)
        def full(a, shape_tail=()):
            out = np.zeros((self.capacity,) + shape_tail, a.dtype)
            out[:n] = a
            return out
        real = backend.np_real()
        self.centre.from_numpy(full(centres.astype(real), (2,)))
        self.radius.from_numpy(full(np.broadcast_to(radii, (n,)).astype(real)))
        self.color.from_numpy(full(rgb.astype(real), (3,)))
        getattr(self, extra_name).from_numpy(full(extra))
        return n

    def draw2d(self, view, x, rgb, layer, radius_world):
        """Discs of radius ``radius_world`` at ``x`` (M, 2); layer 1 is drawn over layer 0."""
        if len(x) > self.capacity:
            raise ValueError("more particles than the renderer was made for")
        centres = view.to_pixels(x)
        n = self._upload(centres, np.float64(radius_world * view.scale), rgb, "layer", layer.astype(np.int32))
        self._clear(-1)
        if n:
            self._splat(n, False)
        self._resolve(max(n, 1), False, ti.Vector(BACKGROUND_RGB))
        return self._finish_image()

    def draw3d(self, camera, x, rgb, radius_world):
        """Shaded spheres of radius ``radius_world`` at ``x`` (M, 3) seen from ``camera``."""
        r_, u_, f_ = camera.basis()
        rel = x - camera.position
        z = rel @ f_
        front = z > 1e-6
        focal = 0.5 * self.height / math.tan(math.radians(camera.fov) / 2)
        zc = np.where(front, z, 1.0)
        cx = 0.5 * self.width + focal * (rel @ r_) / zc
        cy = 0.5 * self.height + focal * (rel @ u_) / zc
        rad = np.where(front, focal * radius_world / zc, 0.0)
        zmax = float(z[front].max()) if front.any() else 1.0
        depth = np.where(front, np.clip(z / (zmax * 1.001) * (2**30), 0, 2**30), 2**30).astype(np.int64)
        n = self._upload(np.stack([cx, cy], 1), rad, rgb, "depth", depth)
        self._clear(np.int64(0x7FFFFFFFFFFFFFFF))
        if n:
            self._splat(n, True)
        self._resolve(max(n, 1), True, ti.Vector(BACKGROUND_RGB))
        return self._finish_image()
