#!/usr/bin/env bash
# The default model's recipe (docs/default-model.md): synthetic dives only, trained from scratch on the CPU.
#
#   tools/default_model.sh data      # 20 dives x 30 frames (every scene and water type) + a 16-frame validation dive
#   tools/default_model.sh train     # stage 1 at 384x288; starts the run, or resumes it (rerun after a stop)
#   tools/default_model.sh finetune  # stage 2 at 640x480 from stage 1's last epoch; starts or resumes
#   tools/default_model.sh eval [CHECKPOINT]   # both protocols on the 12 real FLSea example frames, beside S1
#   tools/default_model.sh ship [CHECKPOINT]   # copy (f32) to models/uwdepth-default.safetensors
#
# CHECKPOINT defaults to the newest epoch (stage 2's, else stage 1's). The shipped model is stage 1's epoch 7:
#   EPOCHS=8 tools/default_model.sh train && tools/default_model.sh ship      (docs/default-model.md says why)
#
# ROOT: the run folder, outside the repository (default /var/tmp/uwdepth-runs); UWDEPTH: the binary (default
# target/release/uwdepth, or $CARGO_TARGET_DIR's); EPOCHS: stage 1's epochs in total (default 20); FINETUNE_EPOCHS
# (default 1); THREADS (default 2).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
root="${ROOT:-/var/tmp/uwdepth-runs}"
bin="${UWDEPTH:-${CARGO_TARGET_DIR:-$repo/target}/release/uwdepth}"
bin="$(realpath "$bin")"
threads="${THREADS:-2}"
run="$root/default-model-v6-384"
fine="$root/default-model-v6-640"
mkdir -p "$root"
cd "$root"

# The newest epoch checkpoint: stage 2's if it has one, else stage 1's.
latest() {
  local found
  found="$(ls "$fine"/checkpoints/epoch_*.safetensors 2>/dev/null | sort -V | tail -1)"
  [ -n "$found" ] || found="$(ls "$run"/checkpoints/epoch_*.safetensors | sort -V | tail -1)"
  echo "$found"
}

case "${1:-}" in
  data)
    mkdir -p dm-data
    i=0
    for scene in seafloor structures pier canyon; do
      for water in jerlov-i jerlov-iii coastal-1c coastal-5c coastal-9c; do
        i=$((i + 1))
        # Half the dives with the reference extractor's SIFT priors, half with random priors and 3 % noise;
        # every third dive in lanes (downward-looking survey), the others forward.
        src=sift; noise=0; [ $((i % 2)) -eq 0 ] && { src=random; noise=0.03; }
        motion=forward; [ $((i % 3)) -eq 0 ] && motion=lanes
        out=dm-data/${scene}-${water}-s$i
        [ -f "$out/dataset.csv" ] || "$bin" synth --scene $scene --water $water --seed $i --frames 30 \
          --size 640x480 --motion $motion --prior-source $src --priors 300 --prior-noise $noise \
          --threads "$threads" --out "$out" > /dev/null
        sed "s#^#${scene}-${water}-s$i/#; s#,#,${scene}-${water}-s$i/#g" "$out/dataset.csv"
      done
    done > dm-data/train.csv
    [ -f synth/val-structures-s9/dataset.csv ] || "$bin" synth --scene structures --seed 9 --frames 16 \
      --size 640x480 --threads "$threads" --out synth/val-structures-s9 > /dev/null
    wc -l dm-data/train.csv synth/val-structures-s9/dataset.csv
    ;;
  train)
    if [ -f "$run/state.json" ]; then
      exec "$bin" train --resume "$run" --epochs "${EPOCHS:-20}" --threads "$threads"
    fi
    # Stage 1 at 36 % of the pixels (384x288: a 192x144 target and prior grid, S2's sigma scaled with it), 2.8
    # times the steps per hour. Batch 4 at 1e-4: a first run at batch 2 and 2e-4 diverged (docs/default-model.md).
    # The three augmentations of our own keep the model from reading range from the renders' colour and
    # brightness, from where priors are missing, and from the image alone (docs/default-model.md).
    exec "$bin" train --dataset dm-data/train.csv --val-dataset synth/val-structures-s9/dataset.csv \
      --from-scratch --input-size 384x288 --batch-size 4 --lr 1e-4 --epochs "${EPOCHS:-20}" \
      --photometric-augment --prior-holes --depth-factor-range 0.5,1.5 --checkpoint-every 50 \
      --keep-step-checkpoints 2 --seed 1 --threads "$threads" --out "$run"
    ;;
  finetune)
    if [ -f "$fine/state.json" ]; then
      exec "$bin" train --resume "$fine" --epochs "${FINETUNE_EPOCHS:-1}" --threads "$threads"
    fi
    # Stage 2 at the reference's 640x480, so that the network sees the scale it runs at.
    exec "$bin" train --dataset dm-data/train.csv --val-dataset synth/val-structures-s9/dataset.csv \
      --weights "$(ls "$run"/checkpoints/epoch_*.safetensors | sort -V | tail -1)" --batch-size 4 --lr 3e-5 \
      --epochs "${FINETUNE_EPOCHS:-1}" --photometric-augment --prior-holes --depth-factor-range 0.5,1.5 \
      --checkpoint-every 50 --keep-step-checkpoints 2 --seed 2 \
      --threads "$threads" --out "$fine"
    ;;
  eval)
    checkpoint="${2:-$(latest)}"
    exec "$bin" eval --weights "$checkpoint" --dataset "$repo/examples/flsea/dataset.csv" \
      --out "$root/eval-$(basename "$(dirname "$(dirname "$checkpoint")")")-$(basename "$checkpoint" .safetensors)" \
      --threads "$threads"
    ;;
  ship)
    checkpoint="${2:-$(latest)}"
    # f32: the f16 copy of the shipped model moved depth by up to 4.2 mm on the example frames (limit 1 mm).
    exec "$bin" convert --weights "$checkpoint" --out "$repo/models/uwdepth-default.safetensors"
    ;;
  *)
    sed -n '2,10p' "$0"
    exit 2
    ;;
esac
