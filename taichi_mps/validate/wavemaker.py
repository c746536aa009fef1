"""Piston wave maker: wave height against Biesel's transfer function, wavelength against linear
dispersion, and the sponge zone's reflection.

A flume of still depth h = 0.2 m with a piston at x = 0 (``[[motion]] type = "piston"``,
:func:`taichi_mps.solver.motion.wave_maker`) asked for regular waves of height H = 2 cm at
three periods, and a sponge one wavelength long at its far end; three gauges (``level =
"depth"``, the water column's volume per unit plan area) at 3, 5 and 7 depths from the paddle,
where the paddle's evanescent modes have decayed (e^{-k_1 x}, k_1 ~ pi / h: below 1e-4).

At each gauge the record in the window after the wave train's front and the ramp (from
ramp + x_7h / c_g + 2 T to the end, c_g the linear group velocity) is fitted by least squares
with eta = A cos(w t) + B sin(w t) + C at the paddle's w; the complex amplitudes Z_g = A_g - i B_g
of the three gauges then give the incident and reflected waves,
Z_g = I e^{-i k x_g} + R e^{i k x_g} (Mansard & Funke 1980, Proc. 17th ICCE: the three-gauge
least-squares separation; k of linear dispersion).  Reported: 2 |I| against the target H
(Biesel's ratio gave the stroke), the wavenumber from the phases (the slope of arg Z_g against
x_g, unwrapped) against linear dispersion, and K_R = |R| / |I|.
"""
import math
import os

import numpy as np

from ..scene.schema import scene_from_dict
from ..solver.motion import biesel_ratio, wavenumber
from .report import Report
from .runs import run_scene

G = 9.81
DEPTH = 0.2
HEIGHT = 0.02
PERIODS = (0.8, 1.0, 1.4)
QUICK_PERIODS = (1.0,)
L0 = 0.01
GAUGES = (3.0, 5.0, 7.0)     # in depths from the paddle
RAMP = 2.0                   # periods
SETTLED = 6.0                # periods in the window


def group_velocity(k, depth, g=G):
    w = math.sqrt(g * k * math.tanh(k * depth))
    return 0.5 * (w / k) * (1.0 + 2 * k * depth / math.sinh(2 * k * depth))


def flume(period, l0=L0):
    """The scene dict of the flume for waves of ``period`` (module docstring)."""
    k = wavenumber(period, DEPTH, G)
    lam = 2 * math.pi / k
    xg = [g * DEPTH for g in GAUGES]
    sponge = round((xg[-1] + max(0.5 * lam, 0.6)) / l0) * l0
    end = round((sponge + max(lam, 1.0)) / l0) * l0
    t_front = RAMP * period + xg[-1] / group_velocity(k, DEPTH)
    t_end = t_front + (2 + SETTLED) * period
    return {
        "name": f"wavemaker_T{period:g}",
        "physics": {"rho": 1000.0, "nu": 1e-6, "gravity": [0.0, -G]},
        "particles": {"dim": 2, "l0": l0},
        "fluid": [{"lo": [0.0, 0.0], "hi": [end, DEPTH]}],
        "wall": [{"type": "tank", "name": "flume", "lo": [-20 * l0, 0.0], "hi": [end, 2 * DEPTH]},
                 {"type": "box", "name": "paddle", "lo": [-8 * l0, 0.0], "hi": [0.0, 1.8 * DEPTH]}],
        "motion": [{"solid": "paddle", "type": "piston", "wave_height": HEIGHT, "period": period, "depth": DEPTH,
                    "ramp": RAMP * period}],
        "sponge": [{"lo": [sponge, -5 * l0], "hi": [end, 2 * DEPTH], "direction": "+x"}],
        "domain": {"lo": [-30 * l0, -10 * l0], "hi": [end + 10 * l0, 3 * DEPTH]},
        "numerics": {"dt": 1e-3, "courant": 0.2},
        "run": {"end_time": round(t_end, 3), "output_interval": 0.01},
        "probe": [{"name": f"gauge_{g:g}h", "kind": "water_level", "x": [x], "level": "depth", "reference": DEPTH}
                  for g, x in zip(GAUGES, xg)],
    }, dict(k=k, wavelength=lam, t_window=t_front + 2 * period, gauges=xg)


def fit(t, eta, w):
    """(A, B, C) of eta = A cos(w t) + B sin(w t) + C by least squares."""
    M = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
    return np.linalg.lstsq(M, eta, rcond=None)[0]


def separate(z, xg, k):
    """(I, R) with z_g = I e^{-i k x_g} + R e^{i k x_g}, least squares (Mansard & Funke 1980)."""
    xg = np.asarray(xg)
    M = np.column_stack([np.exp(-1j * k * xg), np.exp(1j * k * xg)])
    return np.linalg.lstsq(M, np.asarray(z), rcond=None)[0]


def measure(period, out_dir, execute, reuse=False, numerics=None):
    raw, geo = flume(period)
    if numerics:
        raw["numerics"].update(numerics)
    scene = scene_from_dict(raw, path=f"validate wavemaker (T = {period:g} s)")
    cols, summ = run_scene(scene, os.path.join(out_dir, f"T{period:g}"), execute, reuse)
    t = np.asarray(cols["t"])
    w = 2 * math.pi / period
    sel = t >= geo["t_window"]
    out = dict(period=period, k=geo["k"], wavelength=geo["wavelength"], status=summ.get("status", "?"),
               kh=geo["k"] * DEPTH, ratio=biesel_ratio("piston", geo["k"] * DEPTH))
    if sel.sum() < 20:
        out.update(height=float("nan"), k_meas=float("nan"), reflection=float("nan"), gauge_heights=[])
        return out
    z, heights = [], []
    for g in GAUGES:
        A, B, _ = fit(t[sel], np.asarray(cols[f"gauge_{g:g}h"])[sel], w)
        z.append(A - 1j * B)
        heights.append(2 * abs(A - 1j * B))
    phase = np.unwrap(np.angle(z))
    # Z_g ~ e^{-i k x_g} for the incident wave: arg falls with x at the rate k
    k_meas = -np.polyfit(geo["gauges"], phase, 1)[0]
    I, R = separate(z, geo["gauges"], geo["k"])
    out.update(height=float(2 * abs(I)), k_meas=float(k_meas), reflection=float(abs(R) / abs(I)),
               gauge_heights=[float(h) for h in heights], series=(t, {g: np.asarray(cols[f"gauge_{g:g}h"]) for g in GAUGES}),
               t_window=geo["t_window"])
    return out


def run(out_dir, execute, quick=False, reuse=False, numerics=None, plots=True):
    rep = Report(out_dir, "Piston wave maker: Biesel's transfer function, linear dispersion, the sponge's reflection")
    given = ", ".join(f"{k} = {v!r}" for k, v in (numerics or {}).items())
    rep.text(f"A flume of still depth h = {DEPTH} m, l0 = {L0} m (h/l0 = {DEPTH / L0:g}), a piston asked for waves "
             f"of H = {HEIGHT * 100:g} cm (stroke from Biesel's H/S), ramped over {RAMP:g} periods; a sponge one "
             f"wavelength long at the far end; gauges at {', '.join(f'{g:g}' for g in GAUGES)} h. "
             f"The {'package default method' if not given else 'method with ' + given}. Each gauge's record after the "
             f"front and the ramp is fitted at the paddle's frequency; the three complex amplitudes are split into "
             "incident and reflected waves (Mansard & Funke 1980). Targets: incident height within 5% of H, "
             "wavelength within 3% of linear dispersion, reflection K_R <= 10% (`taichi_mps/validate/wavemaker.py`).")
    results = [measure(T, out_dir, execute, reuse, numerics) for T in (QUICK_PERIODS if quick else PERIODS)]
    rows = []
    for m in results:
        lam_meas = 2 * math.pi / m["k_meas"] if m["k_meas"] == m["k_meas"] and m["k_meas"] > 0 else float("nan")
        rows.append([f"{m['period']:g}", f"{m['kh']:.3f}", f"{m['ratio']:.3f}", m["status"],
                     f"{m['height'] * 100:.3f}", f"{(m['height'] / HEIGHT - 1) * 100:+.1f}%",
                     ", ".join(f"{h * 100:.2f}" for h in m["gauge_heights"]),
                     f"{lam_meas:.3f}", f"{m['wavelength']:.3f}", f"{(lam_meas / m['wavelength'] - 1) * 100:+.1f}%",
                     f"{m['reflection'] * 100:.1f}%"])
    rep.table("Regular waves at three periods",
              ["T (s)", "kh", "Biesel H/S", "status", "incident H (cm)", "vs target", "gauge H (cm)",
               "wavelength (m)", "linear (m)", "vs linear", "K_R"], rows)
    if plots:
        _plot(rep, results)
    rep.write()
    return rep, results


def _plot(rep, results):
    plt = rep.pyplot()
    if plt is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=100, constrained_layout=True)
    kh = np.linspace(0.2, 3.0, 200)
    axes[0].plot(kh, [biesel_ratio("piston", v) for v in kh], "k-", lw=1, label="Biesel (piston)")
    for m in results:
        if m["height"] == m["height"]:
            s = HEIGHT / m["ratio"]
            axes[0].plot([m["kh"]], [m["height"] / s], "o", label=f"T = {m['period']:g} s")
    axes[0].set_xlabel("kh")
    axes[0].set_ylabel("H / S")
    axes[0].legend(fontsize=8)
    m = results[len(results) // 2]
    if "series" in m:
        t, ser = m["series"]
        for g, eta in ser.items():
            axes[1].plot(t, (eta - DEPTH) * 100, lw=0.8, label=f"{g:g} h")
        axes[1].axvline(m["t_window"], color="k", lw=0.6, ls=":")
        axes[1].set_xlabel("t (s)")
        axes[1].set_ylabel(f"eta (cm), T = {m['period']:g} s")
        axes[1].legend(fontsize=8)
    rep.figure(fig, "wavemaker.png", "Wave height over stroke against Biesel's transfer function; gauge records")
    plt.close(fig)


def headline(results):
    out = []
    for m in results:
        lam = 2 * math.pi / m["k_meas"] if m["k_meas"] == m["k_meas"] and m["k_meas"] > 0 else float("nan")
        h_err = m["height"] / HEIGHT - 1
        l_err = lam / m["wavelength"] - 1
        out.append(("Piston wave maker (Biesel; linear dispersion)",
                    f"T = {m['period']:g} s: incident H error, wavelength error, K_R",
                    f"{h_err * 100:+.1f}%, {l_err * 100:+.1f}%, {m['reflection'] * 100:.1f}%",
                    "<= 5%, <= 3%, <= 10%",
                    abs(h_err) <= 0.05 and abs(l_err) <= 0.03 and m["reflection"] <= 0.10))
    return out
