"""Time one 1280x720 frame of each renderer on a shipped scene's initial particles.

    python benchmarks/render_frames.py [SCENE ...]     (default: dam_break_2d hydrostatic_3d)

Prints ms per frame (mean of 5 after one warm-up) for GGUI (if Vulkan works) and raster,
for the drawing alone and with annotation + PNG encoding.
"""
import sys
import tempfile
import time

import numpy as np

import taichi_mps as tm
from taichi_mps.scene.catalog import resolve_scene
from taichi_mps.scene.schema import load_scene
from taichi_mps.render import FrameRenderer, tank_boxes
from taichi_mps.render.ggui import ggui_available
from taichi_mps.scene.build import build_particles


def snapshot(scene):
    x, kind, v = build_particles(scene)
    rng = np.random.default_rng(0)
    return {"x": x, "v": v, "p": rng.random(len(x)) * 1000, "n": np.ones(len(x)), "kind": kind}


def main(names):
    tm.init(arch="cpu", precision="f64")
    for name in names:
        scene = load_scene(resolve_scene(name))
        scene.render.width, scene.render.height = 1280, 720
        snap = snapshot(scene)
        for which in (["ggui"] if ggui_available() else []) + ["raster"]:
            with tempfile.TemporaryDirectory() as out:
                fr = FrameRenderer(scene.render, scene.particles.dim, scene.particles.l0, out, len(snap["x"]),
                                   which=which, title=name, cutaway=tank_boxes(scene))
                fr.image(snap, 0.0)
                t = time.perf_counter()
                for _ in range(5):
                    fr.image(snap, 0.0)
                draw = (time.perf_counter() - t) / 5
                t = time.perf_counter()
                for k in range(5):
                    fr.frame(snap, 0.0, k)
                full = (time.perf_counter() - t) / 5
                print(f"{name:16s} {len(snap['x']):7d} particles  {fr.name:6s}  image {draw * 1e3:7.1f} ms"
                      f"  image+png {full * 1e3:7.1f} ms", flush=True)
                if which == "ggui":
                    from taichi_mps.render.ggui import close_live_window

                    close_live_window()


if __name__ == "__main__":
    main(sys.argv[1:] or ["dam_break_2d", "hydrostatic_3d"])
