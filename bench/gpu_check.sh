#!/usr/bin/env bash
# The GPU check, one prepared script for a machine with CUDA (run from the repository root, in an
# environment where `pip install -e ".[test]"` has been done):
#     bash bench/gpu_check.sh [OUT]
# 1. the CUDA tests (tests/test_cuda.py: the tiny pipeline with --device cuda);
# 2. the README run on CUDA (12 built-in chairs, cpu preset) with its summary;
# 3. bench/coseg.py on COSEG chairs on CUDA, full variant, with a larger decoder (8 x 256, 5000 steps).
# Each step prints its wall time; the tables are those of the CPU runs, for comparison.
set -euo pipefail
OUT=${1:-/tmp/gpu_check}
mkdir -p "$OUT"
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print('device:', torch.cuda.get_device_name(0))"
step() { local t0=$SECONDS; echo "== $1"; shift; "$@"; echo "== $(( SECONDS - t0 )) s"; }
step "CUDA tests" python -m pytest -q tests/test_cuda.py
step "README run on CUDA" genanalysis run --data builtin:chair:12 --workspace "$OUT/readme" --preset cpu --device cuda
step "ladder of the README run" python bench/ladder.py "$OUT/readme"
step "COSEG chairs on CUDA, 8 x 256 decoder" python bench/coseg.py --out "$OUT/coseg" --preset cpu --device cuda \
    --variants full --sets coseg_chairs --quiet \
    --set model.width=256 --set model.depth=8 --set train.steps=5000 --set train.shapes_per_batch=16
