"""Golden data for uwdepth's fusion of a prediction with its priors (crates/dense-priors/src/fusion.rs), written
from the description in its module docs with numpy alone: S1/S2 by brute force, the log-ratio at each prior's
rounded pixel clamped to +-ln 2, the inverse-distance mean of the 16 nearest priors on nodes every 4 px (and the
last row and column), bilinear between nodes, then S2 * S1 + (1 - S2) * aligned; sigma times the factors and 1 - S2.

Run from the repository root with numpy installed (tested: numpy 2.4):
    python tools/golden_prior_fusion.py
Writes testdata/fusion/: depth.npy and sigma.npy (the prediction, 60 x 80 float32), priors.csv (row,column,depth
in that grid: sub-pixel, with one prior off the grid, one with depth 0 and one 10x the prediction, which the clamp
limits), fused_depth.npy and fused_sigma.npy.
"""
import os

import numpy as np

OUT = "testdata/fusion"
H, W = 60, 80
SIGMA_PX = 10.0 * H / 240  # S2's sigma scaled to the grid, as PriorMapConfig::scaled
NEIGHBOURS, MAX_RATIO, STEP, MIN_D = 16, 2.0, 4, 0.5

rng = np.random.default_rng(7)
rows, cols = np.mgrid[0:H, 0:W].astype(np.float64)
depth = (1.5 + 0.04 * rows + 0.01 * cols + 0.3 * np.sin(cols / 9.0)).astype(np.float32)
sigma = (0.05 * depth).astype(np.float32)
n = 40
pr = rng.uniform(0, H - 1, n)
pc = rng.uniform(0, W - 1, n)
truth = 1.3 * (1.5 + 0.04 * pr + 0.01 * pc) + 0.2 * np.cos(pr / 7.0)
pd = truth.copy()
pr[5], pc[5] = -4.0, 10.0  # off the grid: in S1/S2, not an anchor
pd[6] = 0.0  # unusable depth: in neither
pd[7] = 10 * depth[int(np.round(pr[7])), int(np.round(pc[7]))]  # clamped to a factor 2

usable = pd > 0
ur, uc, ud = pr[usable], pc[usable], pd[usable]
sr, sc = np.round(ur), np.round(uc)  # half to even, as torch.round
d2 = (rows[..., None] - sr) ** 2 + (cols[..., None] - sc) ** 2
nearest = np.argmin(d2, axis=-1)  # ties: the first point
s1 = ud[nearest].astype(np.float32)
s2 = np.exp(-np.min(d2, axis=-1) / (2 * SIGMA_PX**2)).astype(np.float32)

inside = (sr >= 0) & (sc >= 0) & (sr < H) & (sc < W)
ar, ac = ur[inside], uc[inside]
pred_at = depth[sr[inside].astype(int), sc[inside].astype(int)].astype(np.float64)
log_ratio = np.clip(np.log(ud[inside] / pred_at), -np.log(MAX_RATIO), np.log(MAX_RATIO))


def nodes(length):
    v = list(range(0, length, STEP))
    return v + [length - 1] if v[-1] + 1 < length else v


nr, nc = nodes(H), nodes(W)
field = np.zeros((len(nr), len(nc)))
for i, r in enumerate(nr):
    for j, c in enumerate(nc):
        dist = np.hypot(ar - r, ac - c)
        k = np.argsort(dist, kind="stable")[:NEIGHBOURS]
        w = 1 / np.maximum(dist[k], MIN_D)
        field[i, j] = np.sum(w * log_ratio[k]) / np.sum(w)
log_field = np.stack([np.interp(np.arange(W), nc, field[i]) for i in range(len(nr))])
log_field = np.stack([np.interp(np.arange(H), nr, log_field[:, j]) for j in range(W)], axis=1)
factors = np.exp(log_field)
aligned = depth * factors
fused_depth = (s2 * s1 + (1 - s2) * aligned).astype(np.float32)
fused_sigma = (sigma * factors * (1 - s2)).astype(np.float32)

os.makedirs(OUT, exist_ok=True)
np.save(f"{OUT}/depth.npy", depth)
np.save(f"{OUT}/sigma.npy", sigma)
np.save(f"{OUT}/fused_depth.npy", fused_depth)
np.save(f"{OUT}/fused_sigma.npy", fused_sigma)
with open(f"{OUT}/priors.csv", "w") as f:
    f.write("row,column,depth\n")
    for r, c, d in zip(pr, pc, pd):
        f.write(f"{float(r)!r},{float(c)!r},{float(d)!r}\n")
print("fused depth", fused_depth.min(), fused_depth.max(), "anchors", inside.sum())
