"""Ground-truth pairs from the example frames: each frame is re-rendered from a second, known camera pose with
its GT depth (forward splatting with a z-buffer; holes filled by cv2.inpaint), and OpenCV 5.1's matching precision
and recall on the pair (reference pipeline: 640x480 INTER_LINEAR, SIFT 62 per patch of the 4x4 grid, BFMatcher L2
cross-check, findFundamentalMat LMEDS and RANSAC 3 px).

A match (source keypoint s, second-view keypoint w, both in 640x480 pixels) is correct when s, lifted with the GT
depth at its nearest full-resolution pixel and moved by the known pose, lands within 1 px of w. Matches on unknown
depth are left out. Intrinsics (not part of FLSea's example data): f = 700 px, principal point at the centre of
968x608. Pose: X_second = R X_source + t, R a 2 degree turn about the camera's y axis, t = (0.08, 0.02, 0.05) m.

Writes testdata/warped/<stem>_second.png and testdata/warped/opencv.csv (for the matches in their order, and the
median precision and recall over 10 match orders, tools/opencv_inliers.py).

    pip install opencv-python-headless==5.1.0.95 numpy
    python3 tools/golden_warped_views.py
"""

import csv
import math
import os

import cv2
import numpy as np
from opencv_inliers import METHODS, inlier_stats

ROOT = os.path.join(os.path.dirname(__file__), "..")
EX = os.path.join(ROOT, "examples/flsea")
OUT = os.path.join(ROOT, "testdata/warped")
FRAMES = ["0000", "0002"]
F, W, H = 700.0, 968, 608
CX, CY = (W - 1) / 2, (H - 1) / 2
YAW = math.radians(2.0)
R = np.array([[math.cos(YAW), 0, math.sin(YAW)], [0, 1, 0], [-math.sin(YAW), 0, math.cos(YAW)]])
T = np.array([0.08, 0.02, 0.05])
TOL = 1.0


def warp(img, depth):
    v, u = np.mgrid[0:H, 0:W]
    valid = depth > 0
    z = depth[valid]
    X = np.stack([(u[valid] - CX) / F * z, (v[valid] - CY) / F * z, z], 1) @ R.T + T
    uu = np.round(F * X[:, 0] / X[:, 2] + CX).astype(int)
    vv = np.round(F * X[:, 1] / X[:, 2] + CY).astype(int)
    inside = (X[:, 2] > 0) & (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
    out = np.zeros_like(img)
    zbuf = np.full((H, W), np.inf)
    src = img[valid]
    order = np.argsort(-X[:, 2])  # far first, near overwrites
    for i in order[inside[order]]:
        out[vv[i], uu[i]] = src[i]
        zbuf[vv[i], uu[i]] = X[i, 2]
    holes = np.isinf(zbuf).astype(np.uint8)
    return cv2.inpaint(out, holes, 3, cv2.INPAINT_TELEA)


def grid_sift(img):
    sift = cv2.SIFT_create(nfeatures=62, contrastThreshold=0.0)
    pts, descs = [], []
    for i in range(4):
        for j in range(4):
            r0, r1, c0, c1 = i * 120, (i + 1) * 120, j * 160, (j + 1) * 160
            k, d = sift.detectAndCompute(img[r0:r1, c0:c1], None)
            pts += [(kp.pt[0] + c0, kp.pt[1] + r0) for kp in k]
            if d is not None:
                descs.append(d)
    return np.array(pts), np.vstack(descs)


def expected(pts, depth):
    xo = (pts[:, 0] + 0.5) * W / 640 - 0.5
    yo = (pts[:, 1] + 0.5) * H / 480 - 0.5
    d = depth[np.clip(np.round(yo).astype(int), 0, H - 1), np.clip(np.round(xo).astype(int), 0, W - 1)]
    X = np.stack([(xo - CX) / F * d, (yo - CY) / F * d, d], 1) @ R.T + T
    u = F * X[:, 0] / X[:, 2] + CX
    v = F * X[:, 1] / X[:, 2] + CY
    return np.stack([(u + 0.5) * 640 / W - 0.5, (v + 0.5) * 480 / H - 0.5], 1), d > 0


def main():
    os.makedirs(OUT, exist_ok=True)
    rows = []
    for stem in FRAMES:
        img = cv2.imread(os.path.join(EX, f"rgb/{stem}.tiff"))
        depth = cv2.imread(os.path.join(EX, f"depth/{stem}_depth.tif"), cv2.IMREAD_UNCHANGED)
        second = warp(img, depth)
        cv2.imwrite(os.path.join(OUT, f"{stem}_second.png"), second)
        a_img = cv2.resize(img, (640, 480))
        b_img = cv2.resize(cv2.imread(os.path.join(OUT, f"{stem}_second.png")), (640, 480))
        pa, da = grid_sift(a_img)
        pb, db = grid_sift(b_img)
        matches = cv2.BFMatcher(cv2.NORM_L2, crossCheck=True).match(da, db)
        a = np.array([pa[m.queryIdx] for m in matches])
        b = np.array([pb[m.trainIdx] for m in matches])
        exp, known = expected(a, depth)
        correct = known & (np.abs(exp - b).max(1) <= TOL)
        for name, method, args in METHODS:
            row = [stem, name, int(known.sum()), int(correct.sum()), *inlier_stats(a, b, known, correct, method, args)]
            rows.append(row)
            print(*row)
    with open(os.path.join(OUT, "opencv.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "method", "matches", "correct", "inliers", "correct_inliers", "precision", "recall",
                    "precision_median", "recall_median"])
        w.writerows(rows)


if __name__ == "__main__":
    main()
