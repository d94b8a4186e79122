#!/usr/bin/env python3
"""Renders a point cloud written by `uwdepth infer --point-cloud` (binary PLY, camera optical frame) as seen from
above and behind the camera, beside its depth and uncertainty heatmaps, for the docs (docs/img/point_cloud.png).
Usage:  pip install plyfile numpy matplotlib
        python3 tools/render_point_cloud.py OUT_DIR STEM docs/img/point_cloud.png
where OUT_DIR holds STEM.ply, STEM_heatmap.png and STEM_sigma_heatmap.png.
"""
import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
from plyfile import PlyData

out_dir, stem, target = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3]
v = PlyData.read(str(out_dir / f"{stem}.ply"))["vertex"].data
x, y, z = (np.asarray(v[n], dtype=np.float64) for n in ("x", "y", "z"))
rgb = np.stack([v["red"], v["green"], v["blue"]], axis=1) / 255.0

fig = plt.figure(figsize=(15, 4.6), dpi=100)
for i, (name, title) in enumerate([("heatmap", "depth (inferno_r: near is bright)"),
                                   ("sigma_heatmap", "uncertainty σ (bright = uncertain)")]):
    ax = fig.add_subplot(1, 3, i + 1)
    ax.imshow(mpimg.imread(str(out_dir / f"{stem}_{name}.png")))
    ax.set_title(title)
    ax.axis("off")
ax = fig.add_subplot(1, 3, 3, projection="3d")
# Optical frame (x right, y down, z forward) drawn with z forward into the picture and y up.
ax.scatter(x, z, -y, c=rgb, s=0.6, linewidths=0)
ax.set_xlabel("x (right) [m]")
ax.set_ylabel("z (forward) [m]")
ax.set_zlabel("-y (up) [m]")
ax.view_init(elev=25, azim=-65)
ax.set_title(f"point cloud: {len(x)} points")
fig.tight_layout()
fig.savefig(target)
print(f"{target}: {len(x)} points")
