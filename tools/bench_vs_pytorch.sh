#!/usr/bin/env bash
# uwdepth beside PyTorch on this machine, in one sitting, alternating A B A B (BENCHMARKS.md's tables).
#
#   tools/bench_vs_pytorch.sh forward [ROUNDS]      # eval forward: PyTorch eager / channels_last / compile / ONNX, uwdepth
#   tools/bench_vs_pytorch.sh train-step [ROUNDS]   # one training step, batch 2
#
# Needs a release build (cargo build --release -p uwdepth) and a Python with torch, safetensors, onnx, onnxruntime
# (PYTHON, default /var/tmp/torch-venv/bin/python; see tools/pytorch_baseline.py). Each line is one process's
# in-process median; rounds alternate the implementations so that a drift of the machine's speed hits all alike.
set -euo pipefail
cd "$(dirname "$0")/.."
what="${1:-forward}"
rounds="${2:-2}"
py="${PYTHON:-/var/tmp/torch-venv/bin/python}"
bin="${UWDEPTH:-${CARGO_TARGET_DIR:-target}/release/uwdepth}"
weights=../shared/fixtures/reference/uw_1.pth
echo "# $(date -u +%Y-%m-%dT%H:%MZ), $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores"
for round in $(seq "$rounds"); do
  for threads in 1 2; do
    if [ "$what" = forward ]; then
      for mode in eager channels_last compile onnx; do
        "$py" tools/pytorch_baseline.py --what forward --mode "$mode" --threads "$threads" --iters 10 2>/dev/null \
          | sed "s/^/round $round: /" || echo "round $round: PyTorch $mode: failed"
        /usr/bin/time -f "round $round: uwdepth whole process: peak %M KB" "$bin" bench model --weights "$weights" \
          --threads "$threads" --iters 10 2>&1 | grep -E '^\| [0-9]|peak' | sed "s/^|/round $round: uwdepth |/"
      done
    else
      "$py" tools/pytorch_baseline.py --what train-step --threads "$threads" --iters 3 2>/dev/null \
        | sed "s/^/round $round: /"
      /usr/bin/time -f "round $round: uwdepth whole process: peak %M KB" "$bin" bench train-step --weights "$weights" \
        --threads "$threads" --iters 3 2>&1 | grep -E '^\| [0-9]|peak' | sed "s/^|/round $round: uwdepth |/"
    fi
  done
done
