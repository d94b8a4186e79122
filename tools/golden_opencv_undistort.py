#!/usr/bin/env python3
"""Golden data for uwdepth-core's undistortion (crates/core/tests/undistort.rs): OpenCV's `undistort` of example
frame 0005 (968x608) with a plumb_bob camera, and `undistortPoints` of a grid of points (converged iteration,
new camera matrix = K), into testdata/undistort/.
Run from the project root:  pip install opencv-python-headless numpy && python3 tools/golden_opencv_undistort.py
"""
import json
import pathlib

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "testdata/undistort"
camera = {"width": 968, "height": 608, "fx": 691.2, "fy": 688.4, "cx": 480.25, "cy": 306.75}
dist = [-0.27, 0.08, 0.0012, -0.0008, -0.009]  # k1 k2 p1 p2 k3
K = np.array([[camera["fx"], 0, camera["cx"]], [0, camera["fy"], camera["cy"]], [0, 0, 1]], dtype=np.float64)
D = np.array(dist, dtype=np.float64)

bgr = cv2.imread(str(ROOT / "examples/flsea/rgb/0005.tiff"))
und = cv2.undistort(bgr, K, D)  # INTER_LINEAR remap, black outside, new camera matrix = K
cv2.imwrite(str(OUT / "0005_undistorted.png"), und)

us, vs = np.meshgrid(np.linspace(0, 967, 23), np.linspace(0, 607, 15))
pts = np.stack([us.ravel(), vs.ravel()], axis=1).reshape(-1, 1, 2)
criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
ideal = cv2.undistortPoints(pts, K, D, None, K, criteria=criteria).reshape(-1, 2)
with open(OUT / "points.csv", "w") as f:
    f.write("u,v,u_undistorted,v_undistorted\n")
    for (u, v), (uu, vu) in zip(pts.reshape(-1, 2), ideal):
        f.write(f"{float(u)!r},{float(v)!r},{float(uu)!r},{float(vu)!r}\n")
yaml = f"""image_width: {camera['width']}
image_height: {camera['height']}
camera_name: golden
camera_matrix:
  rows: 3
  cols: 3
  data: [{camera['fx']}, 0, {camera['cx']}, 0, {camera['fy']}, {camera['cy']}, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [{', '.join(repr(c) for c in dist)}]
"""
(OUT / "camera_info.yaml").write_text(yaml)
print("opencv", cv2.__version__)
