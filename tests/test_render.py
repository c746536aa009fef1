"""Renderers on known scenes, frames and video of a run, re-rendering and plots."""
import json
import math
import os

import imageio.v2 as imageio
import numpy as np
import pytest

from taichi_mps import backend
from taichi_mps.render import make_drawer
from taichi_mps.render.ggui import ggui_available
from taichi_mps.render.view import Camera3D, View2D

from helpers import cli

W, H = 640, 360


def drawers():
    out = ["raster"]
    out.append(pytest.param("ggui", marks=pytest.mark.skipif(not ggui_available(), reason="no Vulkan")))
    return out


@pytest.fixture(scope="module")
def made():
    return {}


def get_drawer(kind, dim, made, f64):
    key = (kind, dim, backend.generation())   # a drawer's fields die with the runtime (conftest)
    if kind == "ggui" or key not in made:  # one GGUI window per process: make it anew
        made[key] = make_drawer(kind, W, H, 64, dim, warn=None)
        assert made[key].name == kind
    return made[key]


@pytest.mark.parametrize("kind", drawers())
def test_2d_particles_land_where_expected(kind, made, f64):
    d = get_drawer(kind, 2, made, f64)
    view = View2D.fit([0, 0], [1, 1], W, H)
    x = np.array([[0.25, 0.5], [0.75, 0.5], [0.5, 0.5]])
    rgb = np.array([[1.0, 0, 0], [0, 0, 1.0], [0.6, 0.6, 0.6]])
    layer = np.array([1, 1, 0])
    img = d.draw2d(view, x, rgb, layer, 0.05)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    px = view.to_pixels(x)
    rows = (H - 1 - px[:, 1]).round().astype(int)  # image rows count from the top
    cols = px[:, 0].round().astype(int)
    assert img[rows[0], cols[0]].tolist() == [255, 0, 0]
    assert img[rows[1], cols[1]].tolist() == [0, 0, 255]
    assert img[5, 5].tolist() == [255, 255, 255]  # background
    # aspect: the unit square is square in pixels and each disc is round, diameter 0.1*scale
    red = (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)
    ys, xs = np.nonzero(red)
    wpx, hpx = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
    assert abs(wpx - hpx) <= 2 and abs(wpx - 0.1 * view.scale) <= 3
    assert abs((px[1, 0] - px[0, 0]) - 0.5 * view.scale) < 1e-9
    assert view.scale * 1.0 <= H  # the whole box fits
    # the grey wall disc at the centre is drawn, under nothing
    assert abs(int(img[rows[2], cols[2], 0]) - 153) <= 2


@pytest.mark.parametrize("kind", drawers())
def test_3d_sphere_projects_to_expected_pixel(kind, made, f64):
    d = get_drawer(kind, 3, made, f64)
    cam = Camera3D(np.array([0.0, -5.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, 1.0]), 40.0)
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    rgb = np.array([[1.0, 0.1, 0.1], [0.1, 0.1, 1.0], [0.1, 1.0, 0.1]])
    img = d.draw3d(cam, x, rgb, 0.2)
    focal = 0.5 * H / math.tan(math.radians(20))
    cy, cx = H // 2, W // 2
    centre = img[cy - 3:cy + 3, cx - 3:cx + 3].reshape(-1, 3).mean(0)
    assert centre[0] > 1.5 * centre[2] and centre[0] > 1.5 * centre[1]      # red sphere in front
    bx = int(round(cx + focal * 1.0 / 5.0))
    blue = img[cy - 2:cy + 2, bx - 2:bx + 2].reshape(-1, 3).mean(0)
    assert blue[2] > 1.5 * blue[0]                                           # blue one to its right
    assert img[5, 5].tolist() == [255, 255, 255]
    assert (img.astype(int).sum(2) < 600).sum() > 500                       # not blank


def test_raster_is_deterministic(made, f64):
    d = get_drawer("raster", 2, made, f64)
    rng = np.random.default_rng(0)
    x = rng.random((60, 2))
    rgb = rng.random((60, 3))
    view = View2D.fit([0, 0], [1, 1], W, H)
    a = d.draw2d(view, x, rgb, np.ones(60, int), 0.04)
    b = d.draw2d(view, x, rgb, np.ones(60, int), 0.04)
    assert np.array_equal(a, b)


def test_forcing_ggui_without_vulkan_is_an_error(tmp_path):
    env_scene = ["hydrostatic_2d", "--end-time", "0.004", "--out", str(tmp_path / "o"), "--renderer", "ggui"]
    res = cli(*env_scene, env_extra={"VK_ICD_FILENAMES": "/nonexistent.json",
                                     "VK_DRIVER_FILES": "/nonexistent.json"})
    if res.returncode == 0:
        pytest.skip("a Vulkan driver was found despite the empty ICD list")
    assert res.returncode == 2 and "mesa-vulkan-drivers" in res.stderr and "Traceback" not in res.stderr


def test_run_with_frames_video_render_and_plot(tmp_path):
    out = tmp_path / "run"
    res = cli("hydrostatic_2d", "--end-time", "0.1", "--frame-every", "0.02", "--out", str(out),
              "--set", "run.snapshot_interval=0.05", "--set", "render.width=320", "--set", "render.height=240")
    assert res.returncode == 0, res.stderr
    frames = sorted(os.listdir(out / "frames"))
    assert frames == [f"frame_{k:05d}.png" for k in range(6)]  # t = 0, 0.02, ..., 0.1
    img = imageio.imread(out / "frames" / frames[-1])
    assert img.shape[:2] == (240, 320)
    reader = imageio.get_reader(str(out / "video.mp4"))
    vid = [f for f in reader]
    assert len(vid) == 6 and vid[0].shape[:2] == (240, 320)
    # re-render from the snapshots (t = 0, 0.05, 0.1) with another colouring
    res = cli("render", str(out), "--color-by", "speed", "--renderer", "raster")
    assert res.returncode == 0, res.stderr
    assert sorted(os.listdir(out / "frames")) == [f"frame_{k:05d}.png" for k in range(3)]
    assert len([f for f in imageio.get_reader(str(out / "video.mp4"))]) == 3
    # plots: one PNG per probe
    pytest.importorskip("matplotlib")
    res = cli("plot", str(out))
    assert res.returncode == 0, res.stderr
    probes = json.loads((out / "summary.json").read_text())["probes"]
    assert sorted(os.listdir(out / "plots")) == sorted([f"{p}.png" for p in probes] + ["diagnostics.png"])
