#!/usr/bin/env bash
# The reliability issue's reproducers run against one uwdepth binary: one Markdown row per case with its exit
# status and the first line it printed. Run it with a binary from before the fixes and with the current one to see
# each case fail before and pass now (docs/reliability.md, "Before and after").
#
#   tools/repro_bad_inputs.sh BIN [WORKDIR]      # e.g. $CARGO_TARGET_DIR/release/uwdepth /tmp/repro
#
# Needs python3 (standard library only) and, for the NaN-weights case, a Python with torch (PYTHON, default
# /var/tmp/torch-venv/bin/python; the case is skipped without it). The full-disk case mounts a small tmpfs and
# needs root (it says "not run" otherwise); the stereo cases need ../shared's Middlebury pair. Every case runs under a 4 GB address-space limit
# and a 60 s timeout, so that an unbounded allocation fails instead of swapping and a hang shows as exit 124.
set -uo pipefail
cd "$(dirname "$0")/.."
bin="$(realpath "$1")"
work="${2:-/tmp/uwdepth-repro}"
py="${PYTHON:-/var/tmp/torch-venv/bin/python}"
weights="$(realpath ../shared/fixtures/reference/uw_1.pth)"
ex="$(realpath examples/flsea)"
mb="$(realpath ../shared/data/middlebury-motorcycle 2>/dev/null)"
rm -rf "$work" && mkdir -p "$work" && cd "$work" || exit 1

# Inputs: headers claiming huge images, a huge npy shape, duplicate stems, bad CSVs, a 1x1 ground truth.
python3 - "$ex" <<'PY'
import struct, sys, zlib, os, shutil
ex = sys.argv[1]
def chunk(kind, data):
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 2, 0, 0, 0)
open("huge.png", "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))
# Baseline JPEG: SOI, a quantisation table, SOF0 claiming 65000x65000 (3 components), Huffman tables, SOS, data.
q = b"\xff\xdb" + struct.pack(">H", 67) + b"\x00" + bytes([1] * 64)
sof = b"\xff\xc0" + struct.pack(">HBHHB", 17, 8, 65000, 65000, 3) + b"\x01\x11\x00\x02\x11\x00\x03\x11\x00"
dc = b"\x00" + bytes([0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0]) + bytes(range(12))
ac = b"\x10" + bytes([0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7d]) + bytes(range(162))
dht = b"\xff\xc4" + struct.pack(">H", 2 + len(dc) + len(ac)) + dc + ac
sos = b"\xff\xda" + struct.pack(">HB", 12, 3) + b"\x01\x00\x02\x00\x03\x00" + b"\x00\x3f\x00"
open("huge.jpg", "wb").write(b"\xff\xd8" + q + sof + dht + sos + b"\x00" * 70000 + b"\xff\xd9")
# npy claiming 2^31 x 2^31 float32 values in a 128-byte file.
header = "{'descr': '<f4', 'fortran_order': False, 'shape': (2147483648, 2147483648), }"
header += " " * (118 - len(header) - 1) + "\n"
open("huge.npy", "wb").write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode())
rgb0, depth0, feat0 = (os.path.join(ex, p) for p in ("rgb/0000.tiff", "depth/0000_depth.tif", "features/0000_features.csv"))
open("npy.csv", "w").write(f"{rgb0},{os.path.abspath('huge.npy')},{feat0}\n")
# Two images with one stem.
os.makedirs("dup", exist_ok=True)
shutil.copy(rgb0, "dup/0000.tiff")
shutil.copy(os.path.join(ex, "rgb/0001.tiff"), "dup/0000.tif")
# A prior depth finite in f64 but not in f32.
rows = open(feat0).read().splitlines()
open("big_prior.csv", "w").write("\n".join(rows[:1] + [rows[1].rsplit(",", 1)[0] + ",1e308"] + rows[2:]) + "\n")
open("big_prior_index.csv", "w").write(f"{rgb0},{depth0},{os.path.abspath('big_prior.csv')}\n")
# A 1x1 ground truth (uncompressed little-endian float32 TIFF).
ifd = [(256, 4, 1, 1), (257, 4, 1, 1), (258, 3, 1, 32), (259, 3, 1, 1), (262, 3, 1, 1), (273, 4, 1, 8 + 2 + 12 * 10 + 4),
       (277, 3, 1, 1), (278, 4, 1, 1), (279, 4, 1, 4), (339, 3, 1, 3)]
tif = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", len(ifd))
for tag, kind, count, value in ifd:
    tif += struct.pack("<HHI", tag, kind, count) + (struct.pack("<HH", value, 0) if kind == 3 else struct.pack("<I", value))
tif += struct.pack("<I", 0) + struct.pack("<f", 2.0)
open("gt1x1.tif", "wb").write(tif)
open("gt1x1.csv", "w").write(f"{rgb0},{os.path.abspath('gt1x1.tif')},{feat0}\n")
# Index CSVs with CR-only line ends and with a byte-order mark.
lines = [f"{os.path.join(ex, 'rgb/%04d.tiff' % i)},{os.path.join(ex, 'depth/%04d_depth.tif' % i)},{os.path.join(ex, 'features/%04d_features.csv' % i)}" for i in range(2)]
open("cr.csv", "w", newline="").write("\r".join(lines) + "\r")
open("bom.csv", "w", encoding="utf-8-sig").write("\n".join(lines) + "\n")
PY
if [ -x "$py" ]; then
  "$py" - "$weights" <<'PY' 2>/dev/null
import sys, torch
sd = torch.load(sys.argv[1], map_location="cpu")
key = next(k for k in sd if k.endswith("conv_out.0.weight"))
sd[key] = torch.full_like(sd[key], float("nan"))
torch.save(sd, "nan.pth")
PY
fi

echo "| case | exit | last line printed |"
echo "|---|---|---|"
run() { # name, command...
  local name="$1"; shift
  local out status
  out="$( (ulimit -v 4000000; timeout 60 "$@") 2>&1 )"; status=$?
  # The first error, warning or crash line, and the last line when it says something else.
  local lines first last shown
  lines="$(printf '%s\n' "$out" | grep -v '^\s*$' | grep -v "^For more information")"
  first="$(printf '%s\n' "$lines" | grep -iE 'error|warning|panicked|allocation|skipped:|killed|dropped' | head -1)"
  last="$(printf '%s\n' "$lines" | tail -1)"
  shown="${first:-$last}"
  [ -n "$first" ] && [ "$last" != "$first" ] && shown="$first … $last"
  echo "| $name | $status | $(printf '%s' "$shown" | cut -c1-220 | sed 's/|/\\|/g') |"
}
infer=("$bin" infer --no-priors)
run "PNG header claiming 100000x100000" "${infer[@]}" --weights "$weights" --image huge.png --out out-png
run "JPEG SOF claiming 65000x65000" "${infer[@]}" --weights "$weights" --image huge.jpg --out out-jpg
run "npy ground truth claiming 2^31 x 2^31" "$bin" eval --weights "$weights" --dataset npy.csv --methods priors --no-panels --no-plots --prior-counts none --out out-npy
run "--threads 0" "${infer[@]}" --weights "$weights" --image "$ex/rgb/0000.tiff" --threads 0 --out out-t0
run "--threads 10000 (60 s timeout)" "${infer[@]}" --weights "$weights" --image "$ex/rgb/0000.tiff" --threads 10000 --out out-t10000
run "train --input-size 32000x32000" "$bin" train --dataset "$ex/dataset.csv" --from-scratch --input-size 32000x32000 --out out-train
run "prior-maps --height 100000 --width 100000" "$bin" prior-maps --dataset "$ex/dataset.csv" --height 100000 --width 100000 --out out-pm
run "0000.tiff beside 0000.tif" sh -c "'$bin' infer --weights '$weights' --no-priors --images dup --out out-dup && ls out-dup | grep -c depth"
if [ -f nan.pth ]; then
  run "NaN weights (conv_out.0.weight)" "${infer[@]}" --weights nan.pth --image "$ex/rgb/0000.tiff" --out out-nan
fi
run "prior depth 1e308" "$bin" prior-maps --dataset big_prior_index.csv --out out-big
run "eval --dataset with --split test" "$bin" eval --weights "$weights" --dataset "$ex/dataset.csv" --split test --methods priors --no-panels --no-plots --prior-counts none --out out-split
run "1x1 ground truth" "$bin" eval --weights "$weights" --dataset gt1x1.csv --methods priors --no-panels --no-plots --prior-counts none --out out-gt
run "index CSV with CR-only line ends" "$bin" prior-maps --dataset cr.csv --out out-cr
run "index CSV with a byte-order mark" "$bin" prior-maps --dataset bom.csv --out out-bom
run "--panel-frames 99,nosuch" "$bin" eval --weights "$weights" --dataset "$ex/dataset.csv" --methods priors --no-plots --prior-counts none --panel-frames 99,nosuch --out out-panels
run "an output folder under a file" "${infer[@]}" --weights "$weights" --image "$ex/rgb/0000.tiff" --out /etc/hostname/out

# Geometry: a synthetic sequence with poses, and intrinsics that are not a camera.
"$bin" synth --frames 4 --priors 0 --seed 2 --size 320x240 --out seq >/dev/null 2>&1
python3 - <<'PY'
import json
k = json.load(open("seq/intrinsics.json"))
for name, fx in (("k0.json", 0.0), ("k1e160.json", 1e160)):
    json.dump(dict(k, fx=fx), open(name, "w"))
PY
export bin weights
# The helpers below run inside `run` (bash -c): each prints what it wrote after the command and exits with the
# command's status.
rows_in() { # folder: the prior rows written and how many have a non-finite depth
  local files=("$1"/*_features.csv)
  if [ -e "${files[0]}" ]; then
    echo "$(cat "${files[@]}" | grep -vc '^row') rows written, $(cat "${files[@]}" | grep -ciE 'nan|inf') of them not finite"
  else
    echo "no prior file written"
  fi
}
poses_case() { # intrinsics gap out
  "$bin" priors --images seq/imgs --poses seq/poses.txt --intrinsics "$1" --gap "$2" --out "$3"; local status=$?
  rows_in "$3"; return $status
}
stereo_case() { # left right doffs out
  "$bin" priors --stereo "$1" "$2" --focal-px 994.978 --baseline-m 0.193001 --doffs-px "$3" --out "$4" --overwrite
  local status=$?; rows_in "$4"; return $status
}
resume_case() { # run folder, batch size: resume to a second epoch; says the batch size the run then records
  "$bin" train --resume "$1" --dataset two.csv --epochs 2 --batch-size "$2" --input-size 320x256 --threads 2
  local status=$?; echo "config.json: $(tr -d ' \n' < "$1/config.json" | grep -o '"batch_size":[0-9]*')"; return $status
}
export -f rows_in poses_case stereo_case resume_case
run "intrinsics with fx = 0" bash -c 'poses_case k0.json 1 out-k0'
run "intrinsics with fx = 1e160" bash -c 'poses_case k1e160.json 1 out-k160'
run "priors --poses --gap 0" bash -c 'poses_case seq/intrinsics.json 0 out-gap0'

# Stereo: the Middlebury pair given twice, swapped, with a NaN or a negative offset, and a folder missing a right image.
if [ -f "$mb/motorcycle_left.png" ]; then
  export L="$mb/motorcycle_left.png" R="$mb/motorcycle_right.png"
  run "--stereo with one image twice" bash -c 'stereo_case "$L" "$L" 31.086 out-twice'
  run "--stereo with the pair swapped" bash -c 'stereo_case "$R" "$L" 31.086 out-swap'
  run "--doffs-px nan" bash -c 'stereo_case "$L" "$R" nan out-nan-doffs'
  run "--doffs-px -31 (a negative number)" bash -c 'stereo_case "$L" "$R" -31 out-neg'
  mkdir -p pairs/left pairs/right && cp "$L" pairs/left/a.png && cp "$L" pairs/left/b.png && cp "$R" pairs/right/a.png
  run "a stereo folder without one right image" bash -c 'stereo_case pairs/left pairs/right 31.086 out-pairs'
fi

# A full disk: a 256 KB tmpfs (needs root) as the output folder of a 1.2 MB depth TIFF.
mkdir -p tiny
if mount -t tmpfs -o size=256k tmpfs tiny 2>/dev/null; then
  run "a full disk while writing the depth TIFF" "${infer[@]}" --weights "$weights" --image "$ex/rgb/0000.tiff" --out tiny/out
  umount tiny
else
  echo "| a full disk while writing the depth TIFF | not run | mounting a tmpfs needs root |"
fi

# Resume: a two-frame run, then --resume with another batch size, and a killed writer's temporary file.
head -2 "$ex/dataset.csv" | sed "s|^|$ex/|; s|,|,$ex/|g" > two.csv
"$bin" train --dataset two.csv --from-scratch --epochs 1 --batch-size 2 --input-size 320x256 --threads 2 --out run >/dev/null 2>&1
cp -r run run-tmp
head -c 1000000 /dev/zero > run-tmp/.step_000001.safetensors.tmp-4194303
run "train --resume with another --batch-size" bash -c 'resume_case run 1'
run "a killed writer's temporary file, then --resume" bash -c 'resume_case run-tmp 2; echo "temporaries left: $(ls -a run-tmp | grep -c tmp-)"'
