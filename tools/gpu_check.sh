#!/usr/bin/env bash
# GPU check of the wgpu backend, for a machine with a GPU (e.g. a lent one). Build the binary first, on any machine:
#     cargo build --release -p uwdepth --features wgpu
# then run this from the repository root (../shared beside it, or UWDEPTH_SHARED set):
#     tools/gpu_check.sh [path/to/uwdepth]
# It runs inference on the 12 example frames on the CPU and on `--device wgpu`, compares the depth maps, and times
# the forward pass and a training step on the GPU. Needs the GPU's Vulkan driver (wgpu picks Vulkan on Linux).
set -euo pipefail
bin="${1:-target/release/uwdepth}"
shared="${UWDEPTH_SHARED:-../shared}"
weights="$shared/fixtures/reference/uw_1.pth"
out="${OUT:-out}/gpu-check"
mkdir -p "$out"

"$bin" infer --weights "$weights" --dataset examples/flsea/dataset.csv --format npy --out "$out/cpu" --device cpu
"$bin" infer --weights "$weights" --dataset examples/flsea/dataset.csv --format npy --out "$out/gpu" --device wgpu
python3 - "$out" <<'PY'
import sys, glob, os
import numpy as np
out = sys.argv[1]
worst = 0.0
for cpu in sorted(glob.glob(f"{out}/cpu/*_depth.npy")):
    gpu = os.path.join(f"{out}/gpu", os.path.basename(cpu))
    worst = max(worst, float(np.abs(np.load(cpu) - np.load(gpu)).max()))
print(f"max |cpu - gpu| over 12 frames: {worst:.3e} m")
sys.exit(0 if worst <= 1e-4 else 1)
PY
"$bin" bench model --weights "$weights" --device wgpu --iters 20
"$bin" bench train-step --weights "$weights" --device wgpu --iters 5
