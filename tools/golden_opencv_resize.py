#!/usr/bin/env python3
"""Golden data for uwdepth-core's OpenCV-exact resizes.

Writes testdata/opencv/linear_NNNN.png: cv2.resize(cv2.imread(rgb), (640, 480)) (default INTER_LINEAR), as the
reference feature extractor computes it (spec section 6), for a few example frames; and small_0000.jpg with
OpenCV's decoding of it (small_0000_decoded.png) for the JPEG reader test.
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

# A small JPEG (and OpenCV's decoding of it) for the JPEG reader test.
small = cv2.resize(cv2.imread(str(ROOT / "examples/flsea/rgb/0000.tiff")), (64, 48), interpolation=cv2.INTER_AREA)
cv2.imwrite(str(ROOT / "testdata/opencv/small_0000.jpg"), small, [cv2.IMWRITE_JPEG_QUALITY, 90])
cv2.imwrite(str(ROOT / "testdata/opencv/small_0000_decoded.png"), cv2.imread(str(ROOT / "testdata/opencv/small_0000.jpg")))
