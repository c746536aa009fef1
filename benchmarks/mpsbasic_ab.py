"""Same-run speed against MPS-Basic on its own dam break, alternating, best and median.

    python benchmarks/mpsbasic_ab.py --mps /path/to/MPS-Basic/build/mps [--l0 0.025 0.01 0.005]
        [--rounds 2] [--steps 50] [--warmup 5] [--method default] [--threads 2]

It builds nothing: give it a local build of MPS-Basic (https://github.com/MPS-Basic/MPS-Basic,
CMake + Eigen + yaml-cpp + OpenMP, Release).  For each l0 it writes MPS-Basic's dam break (its
``generate_dambreak.cpp`` geometry: a 0.25 x 0.5 m column in a 1 x 0.6 m tank, 2 wall and 2 dummy
layers) and its shipped ``settings.yml`` with the spacing, dt = 1e-3 s x l0 / 0.025 and no output,
and times MPS-Basic's steps as the difference of two runs (``warmup`` and ``warmup + steps`` steps),
so that its start-up and input reading do not count.  Beside it, in this process, ``bench``'s own
case ``mpsbasic_2d`` (the same geometry, shipped as ``scenes/mpsbasic_2d.toml``) with ``--method``,
timed by ``bench.run_case``.  Rounds alternate the two codes.  Figures are particle-steps per second
(the codes count particles differently: MPS-Basic has 627 at l0 = 0.025, the scene 584).

Without network access for MPS-Basic's FetchContent, a build against system libraries (Debian:
libeigen3-dev, libyaml-cpp-dev, libgomp; fast-cpp-csv-parser's csv.h and argparse's header
copied into deps/) works with this CMakeLists.txt beside the clone in src/ (BENCHMARKS.md entry 18):

    cmake_minimum_required(VERSION 3.12)
    project(mpsbasic_local LANGUAGES CXX)
    set(CMAKE_CXX_STANDARD 17)
    file(GLOB_RECURSE SRCS src/src/*.cpp)
    add_executable(mps ${SRCS})
    find_package(OpenMP REQUIRED)
    find_package(Eigen3 REQUIRED)
    find_package(yaml-cpp REQUIRED)
    target_link_libraries(mps PUBLIC OpenMP::OpenMP_CXX Eigen3::Eigen yaml-cpp)
    target_include_directories(mps PRIVATE deps/csv deps/argparse src/src)

    cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j2
"""
import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

FLUID, WALL, DUMMY = 1, 2, 3   # MPS-Basic's ParticleType (Ghost = 0)

SETTINGS = """dim: 2
particleDistance: {l0!r}
dt: {dt!r}
endTime: {end!r}
outputPeriod: 1000.0
cflCondition: 0.3
numPhysicalCores: {threads}
domainMin: [-0.1, -0.1, 0.0]
domainMax: [1.1, 2.0, 0.0]
defaultDensity: 1000.0
kinematicViscosity: 1.0e-06
xyz-input: true
gravity: [0.0, -9.8, 0.0]
gravity-norm: 9.8
gravity-angle: 0
surfaceDetection-numberDensity-threshold: 0.97
surfaceDetection-particleDistribution: true
surfaceDetection-particleDistribution-threshold: 1.0
pressureCalculationMethod: Implicit
compressibility: 0.45e-09
relaxationCoefficientForPressure: 0.2
soundSpeed: 17.1
collisionDistanceRatio: 0.5
coefficientOfRestitution: 0.2
radiusRatioForNumberDensity: 3.1
radiusRatioForGradient: 2.1
radiusRatioForLaplacian: 3.1
particlesPath: ./input.prof
outputVtkInBinary: true
"""


def dambreak_particles(l0):
    """(type, x, y) of MPS-Basic's generate_dambreak.cpp at spacing l0 (the same box tests,
    in the same order: later regions override earlier ones)."""
    eps = 0.01 * l0

    def inside(x, y, xr, yr):
        return (xr[0] - eps < x) & (x < xr[1] + eps) & (yr[0] - eps < y) & (y < yr[1] + eps)

    ix = np.arange(round(0.0 / l0) - 4, round(1.0 / l0) + 5)
    iy = np.arange(round(0.0 / l0) - 4, round(0.6 / l0) + 5)
    X, Y = np.meshgrid(ix * l0, iy * l0, indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    t = np.zeros(X.shape, int)
    t[inside(X, Y, (-4 * l0, 1 + 4 * l0), (-4 * l0, 0.6))] = DUMMY
    t[inside(X, Y, (-2 * l0, 1 + 2 * l0), (-2 * l0, 0.6))] = WALL
    t[inside(X, Y, (-4 * l0, 1 + 4 * l0), (0.6 - 2 * l0, 0.6))] = WALL
    t[inside(X, Y, (0.0, 1.0), (0.0, 0.6))] = 0
    t[inside(X, Y, (0.0, 0.25), (0.0, 0.5))] = FLUID
    keep = t != 0
    return t[keep], X[keep], Y[keep]


def write_case(folder, l0, steps, threads):
    t, x, y = dambreak_particles(l0)
    with open(os.path.join(folder, "input.prof"), "w") as fh:
        fh.write(f"0\n{len(t)}\n")
        for k, a, b in zip(t, x, y):
            fh.write(f"{int(k)} {float(a)!r} {float(b)!r} 0 0 0 0\n")
    dt = round(1e-3 * l0 / 0.025, 12)
    with open(os.path.join(folder, "settings.yml"), "w") as fh:
        fh.write(SETTINGS.format(l0=l0, dt=dt, end=dt * (steps + 0.5), threads=threads))
    os.makedirs(os.path.join(folder, "out"), exist_ok=True)
    return len(t)


def time_mpsbasic(binary, folder, env):
    t0 = time.perf_counter()
    r = subprocess.run([binary, "-s", "settings.yml", "-o", "out"], cwd=folder, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"MPS-Basic failed in {folder}: {r.stderr[-500:]}")
    return wall


def mpsbasic_rate(binary, l0, steps, warmup, threads, tmp):
    """particle-steps/s of MPS-Basic's steps warmup+1 .. warmup+steps."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    walls = []
    for n in (warmup, warmup + steps):
        folder = tempfile.mkdtemp(prefix=f"l0_{l0:g}_{n}_", dir=tmp)   # MPS-Basic refuses a used output folder
        count = write_case(folder, l0, n, threads)
        walls.append(time_mpsbasic(binary, folder, env))
    return count, count * steps / max(walls[1] - walls[0], 1e-9)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mps", required=True, help="MPS-Basic's executable (a local build)")
    ap.add_argument("--l0", type=float, nargs="+", default=[0.025, 0.01, 0.005])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--method", default="default")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    a = ap.parse_args()
    from taichi_mps import backend
    from taichi_mps.app.bench import Case, run_case

    backend.init("cpu", "f64", quiet=True)
    ours = {l0: [] for l0 in a.l0}
    theirs = {l0: [] for l0 in a.l0}
    counts = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            for l0 in a.l0:
                n, rate = mpsbasic_rate(a.mps, l0, a.steps, a.warmup, a.threads, tmp)
                theirs[l0].append(rate)
                res = run_case(Case("mpsbasic_2d", l0, a.method), a.steps, a.warmup)
                ours[l0].append(res["particle_steps_per_s"])
                counts[l0] = (n, res["particles"])
                print(f"round {r + 1} l0 {l0:g}: MPS-Basic {rate:,.0f} ({n} particles), taichi_mps "
                      f"{a.method} {res['particle_steps_per_s']:,.0f} ({res['particles']}), "
                      f"CG {res['cg_iterations_mean']:.1f} it", flush=True)
    print(f"\nl0 | MPS-Basic particles | ours | MPS-Basic p-steps/s best / median | taichi_mps {a.method} "
          f"best / median | ratio best / median")
    for l0 in a.l0:
        tb, tm = max(theirs[l0]), statistics.median(theirs[l0])
        ob, om = max(ours[l0]), statistics.median(ours[l0])
        print(f"{l0:g} | {counts[l0][0]} | {counts[l0][1]} | {tb:,.0f} / {tm:,.0f} | {ob:,.0f} / {om:,.0f} | "
              f"{ob / tb:.2f}x / {om / tm:.2f}x")


if __name__ == "__main__":
    main()
