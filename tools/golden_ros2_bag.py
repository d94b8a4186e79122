#!/usr/bin/env python3
"""Golden ROS 2 bags for uwdepth's bag reader and writer, made and read by an independent implementation: the
`mcap` and `mcap-ros2-support` Python packages (Foxglove's MCAP writer and CDR codec).

  write        testdata/ros2bag/dive.mcap and what is in it (dive.json), from example frames 0000 and 0001
               downscaled 4x (242x152): bgr8 images, PNG compressed images, CameraInfo, the frames' priors as a
               PointCloud2 in the optical frame, the same points in a "map" frame with the camera's PoseStamped.
               Also frames/ (the downscaled images as PNG, their prior CSVs and intrinsics.json) for `uwdepth infer`.
  check OUT    reads a bag uwdepth wrote, checks its types, stamps, frame ids and encodings, compares its depth
               with the `<stem>_depth_full.tif` files `uwdepth infer --full-res` wrote for the same frames
               (--depth-dir), and writes what it read (--json) for the Rust tests.

Setup: python3 -m venv /tmp/venv && /tmp/venv/bin/pip install mcap mcap-ros2-support numpy pillow
Run from the repository root:
  /tmp/venv/bin/python tools/golden_ros2_bag.py write
  cargo run --release -p uwdepth -- infer --weights ../shared/fixtures/reference/uw_1.pth \
      --images testdata/ros2bag/frames --intrinsics testdata/ros2bag/frames/intrinsics.json --full-res \
      --out /tmp/bag-infer
  cargo run --release -p uwdepth -- bag --in testdata/ros2bag/dive.mcap --priors-topic /slam/points \
      --weights ../shared/fixtures/reference/uw_1.pth --out /tmp/dive-depth.mcap
  /tmp/venv/bin/python tools/golden_ros2_bag.py check /tmp/dive-depth.mcap --depth-dir /tmp/bag-infer \
      --json testdata/ros2bag/dive-depth_read_by_python.json
"""

import argparse
import csv
import hashlib
import json
import math
import os
import sys

import numpy as np
from PIL import Image as PilImage
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

OUT = "testdata/ros2bag"
FRAMES = ["0000", "0001"]
SCALE = 4
# FLSea-like camera (968x608, 70 degrees horizontal field of view), scaled with the image.
FULL_W, FULL_H = 968, 608
F_FULL = (FULL_W / 2) / math.tan(math.radians(70) / 2)
W, H = FULL_W // SCALE, FULL_H // SCALE
FX = FY = F_FULL / SCALE
CX, CY = (W - 1) / 2, (H - 1) / 2
GRID_W, GRID_H = 320, 240
STAMP0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 100_000_000
# The camera's pose in the map frame for the map-frame clouds: a translation and a rotation about the optical axis.
POSE_T = np.array([1.0, -2.0, 0.5])
YAW = math.radians(30)
POSE_R = np.array([[math.cos(YAW), -math.sin(YAW), 0], [math.sin(YAW), math.cos(YAW), 0], [0, 0, 1]])
POSE_Q = [0.0, 0.0, math.sin(YAW / 2), math.cos(YAW / 2)]  # x, y, z, w

SEP = "=" * 80 + "\n"
HEADER_DEF = (
    SEP + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    + SEP + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
IMAGE_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
    "uint8[] data\n" + HEADER_DEF
)
COMPRESSED_DEF = "std_msgs/Header header\nstring format\nuint8[] data\n" + HEADER_DEF
CAMERA_INFO_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\n"
    "float64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
    + HEADER_DEF + SEP + "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\n"
    "uint32 width\nbool do_rectify\n"
)
CLOUD_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\nbool is_bigendian\n"
    "uint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n" + HEADER_DEF + SEP
    + "MSG: sensor_msgs/PointField\nuint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\n"
    "uint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n"
)
POSE_DEF = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n" + HEADER_DEF + SEP
    + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n" + SEP
    + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n" + SEP
    + "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
)


def header(stamp_ns, frame_id):
    return {"stamp": {"sec": stamp_ns // 10**9, "nanosec": stamp_ns % 10**9}, "frame_id": frame_id}


def xyz_cloud(stamp_ns, frame_id, points):
    fields = [{"name": n, "offset": 4 * i, "datatype": 7, "count": 1} for i, n in enumerate("xyz")]
    data = np.asarray(points, dtype="<f4").tobytes()
    return {
        "header": header(stamp_ns, frame_id), "height": 1, "width": len(points), "fields": fields,
        "is_bigendian": False, "point_step": 12, "row_step": 12 * len(points), "data": data, "is_dense": True,
    }


def downscaled(stem):
    rgb = np.asarray(PilImage.open(f"examples/flsea/rgb/{stem}.tiff").convert("RGB"), dtype=np.float64)
    small = rgb.reshape(H, SCALE, W, SCALE, 3).mean(axis=(1, 3))
    return np.clip(np.round(small), 0, 255).astype(np.uint8)


def priors(stem):
    """The frame's priors (grid row, column, depth) and their optical-frame points (float32, as a SLAM node
    publishes them)."""
    grid, xyz = [], []
    with open(f"examples/flsea/features/{stem}_features.csv") as f:
        for row in csv.DictReader(f):
            r, c, z = float(row["row"]), float(row["column"]), float(row["depth"])
            if not (z > 0 and math.isfinite(z)):
                continue
            u = (c + 0.5) * W / GRID_W - 0.5
            v = (r + 0.5) * H / GRID_H - 0.5
            grid.append((r, c, z))
            xyz.append(((u - CX) / FX * z, (v - CY) / FY * z, z))
    return grid, np.asarray(xyz, dtype=np.float32)


def write():
    os.makedirs(f"{OUT}/frames", exist_ok=True)
    expected = {"width": W, "height": H, "fx": FX, "fy": FY, "cx": CX, "cy": CY, "frames": []}
    with open(f"{OUT}/frames/intrinsics.json", "w") as f:
        json.dump({"width": W, "height": H, "fx": FX, "fy": FY, "cx": CX, "cy": CY}, f, indent=2)
    path = f"{OUT}/dive.mcap"
    with open(path, "wb") as f:
        writer = Writer(output=f)
        schemas = {
            name: writer.register_msgdef(name, text)
            for name, text in [
                ("sensor_msgs/msg/Image", IMAGE_DEF), ("sensor_msgs/msg/CompressedImage", COMPRESSED_DEF),
                ("sensor_msgs/msg/CameraInfo", CAMERA_INFO_DEF), ("sensor_msgs/msg/PointCloud2", CLOUD_DEF),
                ("geometry_msgs/msg/PoseStamped", POSE_DEF),
            ]
        }
        for i, stem in enumerate(FRAMES):
            stamp = STAMP0_NS + i * PERIOD_NS
            rgb = downscaled(stem)
            PilImage.fromarray(rgb).save(f"{OUT}/frames/{stem}.png")
            grid, xyz = priors(stem)
            with open(f"{OUT}/frames/{stem}_features.csv", "w", newline="") as out:
                w = csv.writer(out)
                w.writerow(["row", "column", "depth"])
                w.writerows(grid)
            bgr = rgb[:, :, ::-1].copy()
            cam = header(stamp, "camera_optical")
            image = {"header": cam, "height": H, "width": W, "encoding": "bgr8", "is_bigendian": 0, "step": 3 * W,
                     "data": bgr.tobytes()}
            png_path = f"{OUT}/frames/{stem}.png"
            with open(png_path, "rb") as p:
                png = p.read()
            compressed = {"header": cam, "format": "png", "data": png}
            info = {
                "header": cam, "height": H, "width": W, "distortion_model": "plumb_bob", "d": [0.0] * 5,
                "k": [FX, 0, CX, 0, FY, CY, 0, 0, 1], "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
                "p": [FX, 0, CX, 0, 0, FY, CY, 0, 0, 0, 1, 0], "binning_x": 0, "binning_y": 0,
                "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
            }
            in_map = (POSE_R @ xyz.astype(np.float64).T).T + POSE_T
            pose = {"header": header(stamp, "map"), "pose": {
                "position": {"x": POSE_T[0], "y": POSE_T[1], "z": POSE_T[2]},
                "orientation": dict(zip("xyzw", POSE_Q))}}
            # Log order as a robot records it: camera, then the SLAM outputs a little later.
            log = [
                ("/camera/image_raw", "sensor_msgs/msg/Image", image, stamp + 1_000_000),
                ("/camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage", compressed, stamp + 2_000_000),
                ("/camera/camera_info", "sensor_msgs/msg/CameraInfo", info, stamp + 1_000_000),
                ("/slam/points", "sensor_msgs/msg/PointCloud2", xyz_cloud(stamp, "camera_optical", xyz),
                 stamp + 30_000_000),
                ("/slam/map_points", "sensor_msgs/msg/PointCloud2", xyz_cloud(stamp, "map", in_map),
                 stamp + 30_000_000),
                ("/slam/camera_pose", "geometry_msgs/msg/PoseStamped", pose, stamp + 30_000_000),
            ]
            for topic, type_name, msg, log_time in log:
                writer.write_message(topic, schemas[type_name], msg, log_time=log_time, publish_time=log_time)
            expected["frames"].append({
                "stem": stem, "stamp_ns": stamp,
                "rgb_sha256": hashlib.sha256(rgb.tobytes()).hexdigest(),
                "points": xyz.astype(float).tolist(),
                "map_points": in_map.astype(np.float32).astype(float).tolist(),
            })
        writer.finish()
    with open(f"{OUT}/dive.json", "w") as f:
        json.dump(expected, f)
    print(f"wrote {path} ({os.path.getsize(path)} bytes) and {OUT}/dive.json")


def check(bag, depth_dir, json_path):
    with open(f"{OUT}/dive.json") as f:
        expected = json.load(f)
    stems = {fr["stamp_ns"]: fr["stem"] for fr in expected["frames"]}
    read = []
    failures = []
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        profile = reader.get_header().profile
        for schema, channel, message, msg in reader.iter_decoded_messages():
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            entry = {"topic": channel.topic, "type": schema.name, "schema_encoding": schema.encoding,
                     "message_encoding": channel.message_encoding, "stamp_ns": stamp,
                     "log_time_ns": message.log_time, "frame_id": msg.header.frame_id}
            if stamp not in stems:
                failures.append(f"{channel.topic}: stamp {stamp} is not an input image's")
            if msg.header.frame_id != "camera_optical":
                failures.append(f"{channel.topic}: frame_id {msg.header.frame_id!r}")
            if schema.name == "sensor_msgs/msg/Image":
                values = np.frombuffer(msg.data, dtype=">f4" if msg.is_bigendian else "<f4")
                values = values.reshape(msg.height, msg.step // 4)[:, : msg.width]
                finite = values[np.isfinite(values)]
                entry.update({"encoding": msg.encoding, "width": msg.width, "height": msg.height, "step": msg.step,
                              "nan": int(np.isnan(values).sum()), "sum": float(finite.astype(np.float64).sum()),
                              "min": float(finite.min()), "max": float(finite.max())})
                if msg.encoding != "32FC1" or (msg.width, msg.height) != (W, H):
                    failures.append(f"{channel.topic}: {msg.encoding} {msg.width}x{msg.height}")
                if channel.topic.endswith("depth") and depth_dir:
                    tif = np.asarray(PilImage.open(f"{depth_dir}/{stems.get(stamp)}_depth_full.tif"), np.float32)
                    diff = float(np.abs(tif - values).max())
                    entry["max_abs_diff_to_infer_m"] = diff
                    if not diff <= 1e-3:
                        failures.append(f"{channel.topic} at {stamp}: differs from infer's depth by {diff} m")
            elif schema.name == "sensor_msgs/msg/PointCloud2":
                names = [fl.name for fl in msg.fields]
                dt = np.dtype({"names": names, "formats": ["<f4"] * len(names),
                               "offsets": [fl.offset for fl in msg.fields], "itemsize": msg.point_step})
                pts = np.frombuffer(msg.data, dtype=dt, count=msg.width * msg.height)
                rgb = pts["rgb"].view("<u4")
                entry.update({"fields": names, "point_step": msg.point_step, "points": int(msg.width * msg.height),
                              "sum_x": float(pts["x"].astype(np.float64).sum()),
                              "sum_y": float(pts["y"].astype(np.float64).sum()),
                              "sum_z": float(pts["z"].astype(np.float64).sum()),
                              "sum_r": int(((rgb >> 16) & 255).sum()), "sum_b": int((rgb & 255).sum())})
                if names[:4] != ["x", "y", "z", "rgb"] or not np.all(pts["z"] > 0):
                    failures.append(f"{channel.topic}: fields {names} or non-positive z")
            else:
                failures.append(f"{channel.topic}: unexpected type {schema.name}")
            read.append(entry)
    topics = sorted({e["topic"] for e in read})
    summary = {"profile": profile, "topics": topics, "messages": read}
    if profile != "ros2" or any(e["schema_encoding"] != "ros2msg" or e["message_encoding"] != "cdr" for e in read):
        failures.append(f"profile {profile!r} or encodings are not ros2 / ros2msg / cdr")
    if json_path:
        with open(json_path, "w") as f:
            json.dump(summary, f, indent=1)
    for fail in failures:
        print("FAIL:", fail)
    print(f"read {len(read)} messages on {topics}: {'ok' if not failures else 'FAILED'}")
    return 0 if not failures else 1


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("write")
    c = sub.add_parser("check")
    c.add_argument("bag")
    c.add_argument("--depth-dir")
    c.add_argument("--json")
    a = ap.parse_args()
    sys.exit(write() if a.cmd == "write" else check(a.bag, a.depth_dir, a.json))
