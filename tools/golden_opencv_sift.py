"""Golden keypoints of the reference feature extractor (spec §6) with OpenCV, for uwdepth-sparse's tests.

For each bundled example frame: cv2.imread (BGR) -> 640x480 INTER_LINEAR -> 4x4 grid of 120x160 patches ->
cv2.SIFT_create(nfeatures=n, contrastThreshold=0.0).detectAndCompute per patch, keypoints shifted by the patch
origin, for n = 62 (matching) and n = 25 (standalone). Written as testdata/sift/<stem>_n<n>.csv with columns
patch,x,y,size,angle,response,octave (x = column, y = row, in 640x480 pixels).

    pip install opencv-python-headless==5.1.0.95 numpy
    python3 tools/golden_opencv_sift.py
"""

import csv
import glob
import os

import cv2

ROOT = os.path.join(os.path.dirname(__file__), "..")
FRAMES = sorted(glob.glob(os.path.join(ROOT, "examples/flsea/rgb/*.tiff")))
OUT = os.path.join(ROOT, "testdata/sift")
GRID = 4


def patches(img):
    h, w = img.shape[:2]
    for i in range(GRID):
        for j in range(GRID):
            r0, r1 = int(i * h / GRID), int((i + 1) * h / GRID)
            c0, c1 = int(j * w / GRID), int((j + 1) * w / GRID)
            yield i * GRID + j, r0, c0, img[r0:r1, c0:c1]


def main():
    os.makedirs(OUT, exist_ok=True)
    print("OpenCV", cv2.__version__)
    for path in FRAMES:
        stem = os.path.splitext(os.path.basename(path))[0]
        img = cv2.resize(cv2.imread(path), (640, 480))
        for n in (62, 25):
            sift = cv2.SIFT_create(nfeatures=n, contrastThreshold=0.0)
            rows = []
            for k, r0, c0, patch in patches(img):
                kps, _ = sift.detectAndCompute(patch, None)
                for kp in kps:
                    rows.append([k, kp.pt[0] + c0, kp.pt[1] + r0, kp.size, kp.angle, kp.response, kp.octave])
            with open(os.path.join(OUT, f"{stem}_n{n}.csv"), "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["patch", "x", "y", "size", "angle", "response", "octave"])
                for r in rows:
                    w.writerow([r[0]] + [repr(float(v)) for v in r[1:6]] + [r[6]])
            print(stem, n, len(rows))


if __name__ == "__main__":
    main()
