#!/usr/bin/env python3
"""Runs the authors' S1/S2 parametrization (get_depth_prior_from_features, spec section 2.5) with the local PyTorch
on frame 0's 200 selected priors and compares it with the fixture made by torch 2.15 on another CPU.

This shows why uwdepth's S2 test allows last-ulp differences: PyTorch's float32 sqrt/exp on x86 go through MKL VML,
whose results depend on the MKL version and the CPU code path. With torch 2.9.0 on this project's 2-core Xeon VM,
the reference code itself differs from the fixture in 6,775 of 76,800 S2 pixels (max 2.09e-7) while S1 is
identical; uwdepth (correctly rounded float32 sqrt/exp) differs in 5,348 pixels, also max 2.09e-7.

With --bench it instead times the reference function on one thread for random priors (the PyTorch figures of
BENCHMARKS.md).

Run from the project root:  pip install torch numpy && python3 tools/reference_priors_torch.py [--bench]
"""
import statistics
import sys
import time
import json
import pathlib
import struct

import numpy as np
import torch
from torch.distributions.normal import Normal

FIXTURE = pathlib.Path(__file__).resolve().parent.parent.parent / "shared/fixtures/reference/uw_1.safetensors"


def load(path):
    data = path.read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    dtypes = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "U8": np.uint8}
    out = {}
    for key, v in header.items():
        if key != "__metadata__":
            start, end = v["data_offsets"]
            raw = data[8 + n + start : 8 + n + end]
            out[key] = np.frombuffer(raw, dtype=dtypes[v["dtype"]]).reshape(v["shape"])
    return out


def reference_prior(features, height=240, width=320):
    """The authors' algorithm: a K x H x W distance stack, min with first-wins ties, Normal(0, 10) proximity."""
    valid = features[:, 2] > 0.0
    rows = features[valid, 0].round().long()
    cols = features[valid, 1].round().long()
    depths = features[valid, 2]
    stack = torch.empty(0, height, width)
    for r, c in zip(rows, cols):
        dr = (torch.arange(0, height) - r).repeat(width, 1).transpose(0, 1)
        dc = (torch.arange(0, width) - c).repeat(height, 1)
        stack = torch.cat((stack, torch.sqrt(torch.pow(dr, 2) + torch.pow(dc, 2)).unsqueeze(0)), dim=0)
    dist, nearest = torch.min(stack, dim=0)
    normal = Normal(loc=0.0, scale=10.0)
    s2 = torch.exp(normal.log_prob(dist)) / torch.exp(normal.log_prob(torch.zeros(1)))
    return depths[nearest].float(), s2


def compare():
    fx = load(FIXTURE)
    s1, s2 = reference_prior(torch.from_numpy(fx["features_selected"].copy()))
    want = fx["prior"][0]
    print("S1 pixels differing from the fixture:", int((s1.numpy() != want[0]).sum()))
    s2 = s2.numpy()
    print("S2 pixels differing from the fixture:", int((s2.view(np.uint32) != want[1].view(np.uint32)).sum()))
    print("S2 max |difference|:", float(np.abs(s2 - want[1]).max()))


def bench():
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    for height, width, k, runs in [(240, 320, 200, 4), (480, 640, 200, 3), (240, 320, 2000, 1)]:
        feats = np.stack([rng.random(k) * height, rng.random(k) * width, 0.5 + 10 * rng.random(k)], 1)
        times = []
        for _ in range(runs):
            start = time.perf_counter()
            reference_prior(torch.from_numpy(feats), height, width)
            times.append(time.perf_counter() - start)
        kept = times[1:] if runs > 2 else times  # the first run is a warm-up when there are enough
        print(f"{height}x{width} K={k}: median {1e3 * statistics.median(kept):.1f} ms over {len(kept)} run(s)")


print(f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}")
bench() if "--bench" in sys.argv[1:] else compare()
