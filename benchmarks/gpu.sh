#!/usr/bin/env bash
# One-shot GPU check and benchmark (issue 6): install, check correctness on CUDA, time.
#
#   bash benchmarks/gpu.sh [OUT_DIR]
#
# Writes OUT_DIR/gpu_checks.txt (the CUDA test subset), OUT_DIR/bench_cuda_f32.json
# (dam_break_3d at ~640k and ~1.1M particles, f32) and OUT_DIR/bench_300k_{cuda,cpu}.json
# (the CPU-vs-GPU ratio at ~300k particles, f64 on both).  Each stage is time-limited so
# that one slow stage cannot eat the device time of the others.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-${OUT:-renders/bench_gpu}}"
mkdir -p "$OUT"
export TI_SKIP_VERSION_CHECK=ON

python3 -m pip install -q -e ".[test]" || exit 1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
python3 - <<'EOF' || { echo "CUDA backend not available"; exit 1; }
import taichi as ti
ti.init(arch=ti.cuda)
print("taichi cuda ok")
EOF

# Correctness on the device: neighbour search vs brute force, operators vs exact
# derivatives, PCG vs a dense solve (Jacobi on CUDA), the bench smoke test.
timeout 300 python3 -m pytest -q -x --arch cuda tests/test_grid.py tests/test_operators.py \
    tests/test_pcg.py tests/test_bench.py 2>&1 | tail -5 | tee "$OUT/gpu_checks.txt"

# ~640k and ~1.1M particles in f32 (the 20M particle-steps/s target is at ~1M)
timeout 420 python3 -m taichi_mps bench --arch cuda --precision f32 --case dam_break_3d:0.0125 \
    --case dam_break_3d:0.01 --steps 20 --warmup 5 --json "$OUT/bench_cuda_f32.json"

# CPU vs GPU at ~300k particles (l0 = 0.05/3), same precision on both
L0=0.016666666666666666
timeout 240 python3 -m taichi_mps bench --arch cuda --precision f64 --case dam_break_3d:$L0 \
    --steps 10 --warmup 3 --json "$OUT/bench_300k_cuda.json"
timeout 300 python3 -m taichi_mps bench --arch cpu --precision f64 --case dam_break_3d:$L0 \
    --steps 3 --warmup 1 --json "$OUT/bench_300k_cpu.json"
