"""Golden data for uwdepth's ColorJitter (crates/data/src/augment.rs): torchvision's tensor adjust_brightness and
adjust_hue, in both orders, on a crop of example frame 0 and on edge-case pixels (greys, pure colours, 0 and 1).

Run from the repository root with torch and torchvision installed (tested: torch 2.9.0, torchvision 0.24.0):
    python tools/golden_color_jitter.py
Writes testdata/augment/*.npy: input.npy (3*H x W float32 planes) and case_<k>.npy with the same layout, and
cases.txt with one line per case: k brightness hue order.
"""
import numpy as np
import torch
import torchvision.transforms.functional as F
from PIL import Image

OUT = "testdata/augment"
CASES = [(1.07, 0.031, "brightness_first"), (0.93, -0.042, "hue_first"), (1.1, 0.05, "brightness_first"),
         (0.9, -0.05, "hue_first")]

rgb = np.array(Image.open("examples/flsea/rgb/0000.tiff").resize((640, 480)))[200:224, 300:332]
img = torch.from_numpy(rgb.transpose(2, 0, 1).astype(np.float32)) / 255.0
edge = torch.tensor([
    [0.0, 1.0, 0.5, 1.0, 0.0, 0.0, 0.3, 0.999, 0.2, 0.7, 1.0, 0.0, 0.6, 0.25, 0.95, 0.05],
    [0.0, 1.0, 0.5, 0.0, 1.0, 0.0, 0.3, 0.001, 0.2, 0.1, 1.0, 1.0, 0.6, 0.75, 0.05, 0.95],
    [0.0, 1.0, 0.5, 0.0, 0.0, 1.0, 0.3, 0.5, 0.9, 0.1, 0.0, 1.0, 0.1, 0.50, 0.50, 0.50],
], dtype=torch.float32).reshape(3, 1, 16).expand(3, 2, 16).contiguous()
edge = torch.nn.functional.pad(edge, (0, 16), value=0.4)  # to width 32
img = torch.cat([img, edge], dim=1)  # 3 x 26 x 32


def planes(t):
    return t.reshape(3 * t.shape[1], t.shape[2]).numpy().astype(np.float32)


np.save(f"{OUT}/input.npy", planes(img))
with open(f"{OUT}/cases.txt", "w") as f:
    for k, (b, h, order) in enumerate(CASES):
        x = img.clone()
        if order == "brightness_first":
            x = F.adjust_hue(F.adjust_brightness(x, b), h)
        else:
            x = F.adjust_brightness(F.adjust_hue(x, h), b)
        np.save(f"{OUT}/case_{k}.npy", planes(x))
        f.write(f"{k} {b} {h} {order}\n")
print("wrote", OUT)
