"""The reference feature extractor (helper_scripts/extract_dataset_features.py, spec §6) re-run with OpenCV on
the bundled example frames, in list order, for uwdepth-sparse's comparison test.

Writes testdata/priors/<stem>_features.csv (row,column,depth as pandas would, 240x320 grid) and
testdata/priors/summary.csv (stem, source, matches, inliers, rows). The 12 frames are not consecutive, so this
differs from the shipped CSVs (made from each frame's real predecessor): it is what the reference code does on this
list.

    pip install opencv-python-headless==5.1.0.95 numpy
    python3 tools/golden_opencv_priors.py
"""

import csv
import os

import cv2
import numpy as np

ROOT = os.path.join(os.path.dirname(__file__), "..")
EXAMPLES = os.path.join(ROOT, "examples/flsea")
OUT = os.path.join(ROOT, "testdata/priors")
GRID = 4


def detect(img, n_total):
    sift = cv2.SIFT_create(nfeatures=int(n_total / GRID**2), contrastThreshold=0.0)
    h, w = img.shape[:2]
    kps, descs = [], []
    for i in range(GRID):
        for j in range(GRID):
            r0, r1 = int(i * h / GRID), int((i + 1) * h / GRID)
            c0, c1 = int(j * w / GRID), int((j + 1) * w / GRID)
            k, d = sift.detectAndCompute(img[r0:r1, c0:c1], None)
            for kp in k:
                kps.append((kp.pt[1] + r0, kp.pt[0] + c0))  # (row, col)
            if d is not None:
                descs.append(d)
    return np.array(kps, dtype=np.float64).reshape(-1, 2), (np.vstack(descs) if descs else np.zeros((0, 128), np.float32))


def main():
    os.makedirs(OUT, exist_ok=True)
    with open(os.path.join(EXAMPLES, "dataset.csv")) as f:
        rows = [r for r in csv.reader(f) if r]
    summary = []
    prev = None
    for rgb_rel, depth_rel, _ in rows:
        stem = os.path.splitext(os.path.basename(rgb_rel))[0]
        img = cv2.resize(cv2.imread(os.path.join(EXAMPLES, rgb_rel)), (640, 480))
        depth = cv2.resize(cv2.imread(os.path.join(EXAMPLES, depth_rel), cv2.IMREAD_UNCHANGED), (320, 240),
                           interpolation=cv2.INTER_NEAREST)
        kp_match, desc_match = detect(img, 1000)
        source, n_matches, n_inliers = "standalone", 0, 0
        points = None
        if prev is not None:
            matches = cv2.BFMatcher(cv2.NORM_L2, crossCheck=True).match(desc_match, prev[1])
            cur = np.array([kp_match[m.queryIdx] for m in matches])
            old = np.array([prev[0][m.trainIdx] for m in matches])
            n_matches = len(matches)
            # findFundamentalMat takes (x, y).
            _, mask = cv2.findFundamentalMat(cur[:, ::-1].astype(np.float32), old[:, ::-1].astype(np.float32),
                                             cv2.FM_LMEDS)
            inl = cur[mask.ravel() == 1] if mask is not None else np.zeros((0, 2))
            n_inliers = len(inl)
            if n_inliers >= 200:
                source, points = "matched", inl
        if points is None:
            points, _ = detect(img, 400)
        prev = (kp_match, desc_match)
        pts = points * np.array([240 / 480, 320 / 640])
        d = depth[np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int)]
        keep = d > 0
        with open(os.path.join(OUT, f"{stem}_features.csv"), "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["row", "column", "depth"])
            for (r, c), z in zip(pts[keep], d[keep]):
                w.writerow([repr(float(r)), repr(float(c)), repr(float(z))])
        summary.append([stem, source, n_matches, n_inliers, int(keep.sum())])
        print(*summary[-1])
    with open(os.path.join(OUT, "summary.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["stem", "source", "matches", "inliers", "rows"])
        w.writerows(summary)


if __name__ == "__main__":
    main()
