#!/usr/bin/env python3
"""Golden data for uwdepth-core's OpenCV-exact resizes.

Writes testdata/opencv/linear_NNNN.png: cv2.resize(cv2.imread(rgb), (640, 480)) (default INTER_LINEAR), as the
reference feature extractor computes it (spec section 6), for a few example frames.
Run from the project root:  pip install opencv-python-headless numpy && python3 tools/golden_opencv_resize.py
"""
import pathlib

import cv2

ROOT = pathlib.Path(__file__).resolve().parent.parent
FRAMES = ["0000", "0005", "0011"]

for stem in FRAMES:
    bgr = cv2.imread(str(ROOT / "examples/flsea/rgb" / f"{stem}.tiff"))  # BGR uint8
    out = cv2.resize(bgr, (640, 480))
    # imwrite takes BGR and stores RGB, so the PNG holds the RGB of the resized image.
    cv2.imwrite(str(ROOT / "testdata/opencv" / f"linear_{stem}.png"), out)
    print(stem, out.shape, cv2.__version__)
