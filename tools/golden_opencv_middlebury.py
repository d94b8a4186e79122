"""OpenCV 5.1's matching precision and recall on the Middlebury Motorcycle pair (../shared/data), with the
pipeline uwdepth-sparse uses: SIFT on a 4x4 patch grid (62 per patch, contrastThreshold 0) of each native
741x500 image, BFMatcher(NORM_L2, crossCheck=True), findFundamentalMat with FM_LMEDS and FM_RANSAC (3 px, 0.99).
A match is correct when |y_right - y_left| <= 1 px and |(x_left - x_right) - d_gt(left)| <= 1 px, with d_gt the
ground-truth disparity at the rounded left position (matches on unknown disparity are left out).

Writes testdata/middlebury/opencv.csv: method, matches, correct, and for the matches in their order inliers,
correct_inliers, precision, recall; then precision_median and recall_median over 10 match orders
(tools/opencv_inliers.py).

    pip install opencv-python-headless==5.1.0.95 numpy
    python3 tools/golden_opencv_middlebury.py
"""

import csv
import os

import cv2
import numpy as np
from opencv_inliers import METHODS, inlier_stats

ROOT = os.path.join(os.path.dirname(__file__), "..")
DATA = os.path.join(ROOT, "../shared/data/middlebury-motorcycle")
OUT = os.path.join(ROOT, "testdata/middlebury")
TOL_PX = 1.0


def grid_sift(img, per_patch=62, grid=4):
    sift = cv2.SIFT_create(nfeatures=per_patch, contrastThreshold=0.0)
    h, w = img.shape[:2]
    pts, descs = [], []
    for i in range(grid):
        for j in range(grid):
            r0, r1 = int(i * h / grid), int((i + 1) * h / grid)
            c0, c1 = int(j * w / grid), int((j + 1) * w / grid)
            k, d = sift.detectAndCompute(img[r0:r1, c0:c1], None)
            pts += [(kp.pt[0] + c0, kp.pt[1] + r0) for kp in k]
            if d is not None:
                descs.append(d)
    return np.array(pts), np.vstack(descs)


def main():
    os.makedirs(OUT, exist_ok=True)
    left = cv2.imread(os.path.join(DATA, "motorcycle_left.png"))
    right = cv2.imread(os.path.join(DATA, "motorcycle_right.png"))
    disp = np.load(os.path.join(DATA, "motorcycle_disp.npz"))["arr_0"]
    pl, dl = grid_sift(left)
    pr, dr = grid_sift(right)
    matches = cv2.BFMatcher(cv2.NORM_L2, crossCheck=True).match(dl, dr)
    a = np.array([pl[m.queryIdx] for m in matches])
    b = np.array([pr[m.trainIdx] for m in matches])
    h, w = disp.shape
    r = np.clip(np.round(a[:, 1]).astype(int), 0, h - 1)
    c = np.clip(np.round(a[:, 0]).astype(int), 0, w - 1)
    d = disp[r, c]
    known = np.isfinite(d)
    correct = known & (np.abs(b[:, 1] - a[:, 1]) <= TOL_PX) & (np.abs((a[:, 0] - b[:, 0]) - d) <= TOL_PX)
    rows = []
    for name, method, args in METHODS:
        rows.append([name, int(known.sum()), int(correct.sum()), *inlier_stats(a, b, known, correct, method, args)])
        print(*rows[-1])
    with open(os.path.join(OUT, "opencv.csv"), "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["method", "matches", "correct", "inliers", "correct_inliers", "precision", "recall",
                     "precision_median", "recall_median"])
        wr.writerows(rows)


if __name__ == "__main__":
    main()
