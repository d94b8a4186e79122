#!/usr/bin/env python3
"""Reads a Rerun recording written by `uwdepth synth --rerun` with the Rerun Python SDK and checks it against the
sequence's own files (depth TIFFs, prior CSVs, intrinsics.json, poses.txt); writes what it read to
testdata/rerun/synth_read_by_python.json, which crates/cli/tests/cli_rerun.rs compares with Rust's reading of a
recording made by the same command.

    pip install rerun-sdk==0.36.3 numpy pillow
    cargo build --release -p uwdepth --features rerun
    python3 tools/golden_rerun.py "$CARGO_TARGET_DIR/release/uwdepth"

The command and the frame size are chosen so that no resampling is involved: the camera is 320x240, the size of
the prior grid, so the recorded depth is the depth TIFF itself (NaN where it is invalid), and the network-input
image is 640x480, twice the camera (intrinsics and prior positions scale by 2).
"""

import csv
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import rerun
from PIL import Image
from rerun.experimental import RrdReader

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "testdata" / "rerun" / "synth_read_by_python.json"
# Kept in sync with crates/cli/tests/cli_rerun.rs.
SYNTH_ARGS = ["synth", "--frames", "3", "--size", "320x240", "--priors", "40", "--seed", "5", "--threads", "1"]
INPUT_SIZE = (640, 480)


def quaternion_matrix(qx, qy, qz, qw):
    """Rotation matrix (rows) of a unit quaternion, as TUM poses give them."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rows_by_frame(path):
    """{entity: {frame: {column: value}}} of every temporal chunk, and the static entities."""
    temporal, static = {}, set()
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            static.add(chunk.entity_path)
            continue
        batch = chunk.to_record_batch()
        if "frame" not in batch.schema.names:
            continue
        columns = {name: batch.column(name) for name in batch.schema.names if ":" in name}
        for i, frame in enumerate(batch.column("frame").to_pylist()):
            row = temporal.setdefault(chunk.entity_path, {}).setdefault(frame, {})
            for name, column in columns.items():
                value = column[i].as_py()
                if value is not None:
                    row[name] = value
    return temporal, static


def one(value):
    """The single instance of a component (every component is a list of instances)."""
    (instance,) = value
    return instance


def blob(value):
    """The bytes of an image buffer component."""
    return bytes(one(value))


def check(condition, what):
    if not condition:
        sys.exit(f"check failed: {what}")


def main():
    uwdepth = sys.argv[1]
    with tempfile.TemporaryDirectory() as tmp:
        seq, rrd = Path(tmp) / "seq", Path(tmp) / "seq.rrd"
        subprocess.run([uwdepth, *SYNTH_ARGS, "--out", str(seq), "--rerun", str(rrd)], check=True, capture_output=True)
        temporal, static = rows_by_frame(rrd)
        k = json.loads((seq / "intrinsics.json").read_text())
        poses = [list(map(float, line.split())) for line in (seq / "poses.txt").read_text().splitlines() if line and not line.startswith("#")]
        samples = list(csv.reader((seq / "dataset.csv").open()))
        frames = []
        scale = INPUT_SIZE[0] / k["width"]
        for f, (rgb, depth_file, features) in enumerate(samples):
            depth = np.asarray(Image.open(seq / depth_file), dtype=np.float32)
            valid = np.isfinite(depth) & (depth > 0)
            rec = temporal["/world/camera/depth"][f]
            buffer = np.frombuffer(blob(rec["DepthImage:buffer"]), dtype="<f4").reshape(depth.shape)
            check(np.array_equal(np.isnan(buffer), ~valid), f"frame {f}: NaN exactly where the TIFF is invalid")
            check(np.array_equal(buffer[valid], depth[valid]), f"frame {f}: depth equals the TIFF")
            check(one(rec["DepthImage:meter"]) == 1.0, "depth in metres")
            # Pinholes (column-major), principal points at corner-origin pixels (+0.5).
            fx, fy, cx, cy = k["fx"], k["fy"], k["cx"], k["cy"]
            depth_pinhole = np.array(one(rec["Pinhole:image_from_camera"]), dtype=np.float32)
            want = np.array([fx, 0, 0, 0, fy, 0, cx + 0.5, cy + 0.5, 1], dtype=np.float32)
            check(np.allclose(depth_pinhole, want, rtol=1e-6), f"frame {f}: depth pinhole {depth_pinhole} vs {want}")
            image = temporal["/world/camera/image"][f]
            image_pinhole = np.array(one(image["Pinhole:image_from_camera"]), dtype=np.float32)
            want = np.array([fx * scale, 0, 0, 0, fy * scale, 0, (cx + 0.5) * scale, (cy + 0.5) * scale, 1], dtype=np.float32)
            check(np.allclose(image_pinhole, want, rtol=1e-6), f"frame {f}: image pinhole {image_pinhole} vs {want}")
            check(len(blob(image["Image:buffer"])) == INPUT_SIZE[0] * INPUT_SIZE[1] * 3, "RGB at the input size")
            # Priors: the CSV's points at their image positions.
            with (seq / features).open() as fh:
                prior_rows = [(float(r["row"]), float(r["column"])) for r in csv.DictReader(fh)]
            positions = np.array(temporal["/world/camera/image/priors"][f]["Points2D:positions"], dtype=np.float64)
            want = np.array([[(c + 0.5) * scale, (r + 0.5) * scale] for r, c in prior_rows])
            check(positions.shape == want.shape and np.allclose(positions, want, atol=1e-4), f"frame {f}: prior positions")
            # Pose: TUM "t x y z qx qy qz qw", camera to world.
            _, x, y, z, qx, qy, qz, qw = poses[f]
            camera = temporal["/world/camera"][f]
            check(np.allclose(one(camera["Transform3D:translation"]), [x, y, z], atol=1e-5), f"frame {f}: translation")
            mat = np.array(one(camera["Transform3D:mat3x3"])).reshape(3, 3).T  # column-major
            check(np.allclose(mat, quaternion_matrix(qx, qy, qz, qw), atol=1e-5), f"frame {f}: rotation")
            points = temporal["/world/points"][f]["Points3D:positions"]
            check(len(points) == int(valid.sum()), f"frame {f}: one point per valid depth pixel")
            strip = one(temporal["/world/trajectory"][f]["LineStrips3D:strips"])
            check(len(strip) == f + 1, f"frame {f}: trajectory so far")
            check("/s1" in temporal and "/s2" in temporal, "S1 and S2")
            frames.append(
                {
                    "frame": f,
                    "depth_valid": int(valid.sum()),
                    "depth_sum": float(depth[valid].astype(np.float64).sum()),
                    "priors": len(prior_rows),
                    "points": len(points),
                    "trajectory": len(strip),
                    "translation": [x, y, z],
                }
            )
        result = {
            "rerun_sdk": rerun.__version__,
            "command": ["uwdepth", *SYNTH_ARGS, "--out", "SEQ", "--rerun", "SEQ.rrd"],
            "static_entities": sorted(static),
            "entities": sorted(temporal),
            "frames": frames,
            "checked": "depth equals the depth TIFFs (NaN where invalid), metres; pinholes from intrinsics.json; "
            "prior positions from the CSVs; poses from poses.txt; one cloud point per valid pixel",
        }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(f"all checks passed; wrote {OUT}")


if __name__ == "__main__":
    main()
