#!/usr/bin/env python3
"""PyTorch baseline for uwdepth's speed figures (BENCHMARKS.md): the authors' UDFNet, timed on this machine.

The model is written here from ../shared/docs/reference-spec.md §1 (the authors' code is not available offline),
with the authors' state-dict keys, loaded with a strict `load_state_dict` from the reference fixture
`uw_1.pth`. Before timing anything it checks that its prediction on the fixture's inputs matches the authors'
output (`uw_1.safetensors`, `prediction`) within 1e-5 m, so the timed computation is the reference one.

    python3 -m venv /var/tmp/torch-venv && /var/tmp/torch-venv/bin/pip install torch numpy safetensors onnx onnxruntime
    /var/tmp/torch-venv/bin/python tools/pytorch_baseline.py --what forward --threads 1
    /var/tmp/torch-venv/bin/python tools/pytorch_baseline.py --what forward --threads 2 --mode compile
    /var/tmp/torch-venv/bin/python tools/pytorch_baseline.py --what train-step --threads 2
    /var/tmp/torch-venv/bin/python tools/pytorch_baseline.py --what profile --threads 1

`--what forward`: eval forward, batch 1, RGB 480x640 + prior 2x240x320, `torch.inference_mode()`; `--mode` picks
eager (default), `channels_last`, `compile` (torch.compile, inductor) or `onnx` (ONNX Runtime on an export of the
same model). `--what train-step`: spec §5's step (batch 2, train mode, dropout 0.1, the objective with infguidance,
backward, AdamW). `--what profile`: torch.profiler's per-operator table of the forward and of the train step.
Each prints one Markdown table row: median, min, max over `--iters` runs after `--warmup`, and the peak RSS.
"""

import argparse
import math
import os
import resource
import statistics
import sys
import tempfile
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURES = os.path.join(ROOT, "..", "shared", "fixtures", "reference")
N_BINS = 80


# ---------------------------------------------------------------- MobileNetV2 features (torchvision names)
def conv_bn_act(c_in, c_out, kernel, stride, groups=1):
    """torchvision Conv2dNormActivation: conv (no bias) + BN + ReLU6, keys .0 / .1."""
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride, (kernel - 1) // 2, groups=groups, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU6(inplace=True),
    )


class InvertedResidual(nn.Module):
    def __init__(self, c_in, c_out, stride, t):
        super().__init__()
        hidden = c_in * t
        self.use_res = stride == 1 and c_in == c_out
        layers = [] if t == 1 else [conv_bn_act(c_in, hidden, 1, 1)]
        layers += [conv_bn_act(hidden, hidden, 3, stride, groups=hidden), nn.Conv2d(hidden, c_out, 1, bias=False),
                   nn.BatchNorm2d(c_out)]
        self.conv = nn.Sequential(*layers)

    def forward(self, x):
        return x + self.conv(x) if self.use_res else self.conv(x)


class MobileNetV2(nn.Module):
    SETTINGS = [(1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1), (6, 160, 3, 2),
                (6, 320, 1, 1)]

    def __init__(self):
        super().__init__()
        feats = [conv_bn_act(3, 32, 3, 2)]
        c_in = 32
        for t, c, n, s in self.SETTINGS:
            for i in range(n):
                feats.append(InvertedResidual(c_in, c, s if i == 0 else 1, t))
                c_in = c
        feats.append(conv_bn_act(c_in, 1280, 1, 1))
        self.features = nn.Sequential(*feats)
        self.classifier = nn.Sequential(nn.Dropout(0.2), nn.Linear(1280, 1000))  # in the state dict, never run


class Encoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.original_model = MobileNetV2()

    def forward(self, x):
        feats = [x]
        for block in self.original_model.features:
            feats.append(block(feats[-1]))
        return feats


# ---------------------------------------------------------------- decoder (spec §1.3)
class CombinedUpsample(nn.Module):
    def __init__(self, c_in, c_out):
        super().__init__()
        self.convA = nn.Conv2d(c_in, c_out, 3, 1, 1)
        self.convB = nn.Conv2d(c_out, c_out, 3, 1, 1)

    def forward(self, x, skip, prior):
        size = skip.shape[2:]
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=True)
        prior = F.interpolate(prior, size=size, mode="bilinear", align_corners=True)
        x = torch.cat([x, skip, prior], dim=1)
        x = F.leaky_relu(self.convA(x), 0.2)
        return F.leaky_relu(self.convB(x), 0.2)


class Decoder(nn.Module):
    STAGES = [(768, 320, 384), (384, 160, 384), (384, 64, 192), (192, 32, 96), (96, 24, 96), (96, 16, 46)]

    def __init__(self):
        super().__init__()
        self.conv1x1 = nn.Conv2d(1280, 768, 1, 1, 1)  # padding 1: the spec's oddity
        for i, (cx, cs, co) in enumerate(self.STAGES):
            setattr(self, f"up{i}", CombinedUpsample(cx + cs + 2, co))

    def forward(self, feats, prior):
        x = self.conv1x1(feats[19])
        for i, skip in enumerate([feats[18], feats[15], feats[9], feats[6], feats[4], feats[2]]):
            x = getattr(self, f"up{i}")(x, skip, prior)
        return x


# ---------------------------------------------------------------- mini-ViT (spec §1.4)
class PatchTransformerEncoder(nn.Module):
    def __init__(self, c=48, patch=16, heads=4):
        super().__init__()
        layer = nn.TransformerEncoderLayer(c, heads, dim_feedforward=1024)
        self.transformer_encoder = nn.TransformerEncoder(layer, num_layers=4, enable_nested_tensor=False)
        self.embedding_convPxP = nn.Conv2d(c, c, patch, patch, 0)
        self.positional_encodings = nn.Parameter(torch.rand(c, 500))

    def forward(self, x):
        e = self.embedding_convPxP(x).flatten(2)  # N x E x S
        e = e + self.positional_encodings[:, : e.shape[2]].unsqueeze(0)
        return self.transformer_encoder(e.permute(2, 0, 1))  # S x N x E


class MiniVit(nn.Module):
    def __init__(self, n_bins, c=48):
        super().__init__()
        self.patch_transformer_encoder = PatchTransformerEncoder(c)
        self.mlp = nn.Sequential(nn.Linear(c, 256), nn.LeakyReLU(), nn.Linear(256, 256), nn.LeakyReLU(),
                                 nn.Linear(256, n_bins + 1))

    def forward(self, x):
        t = self.patch_transformer_encoder(x.clone())
        head, kernels = t[0], t[1:49].permute(1, 0, 2)  # N x E, N x 48 x E
        n, c, h, w = x.shape
        ram = torch.bmm(x.view(n, c, h * w).permute(0, 2, 1), kernels.permute(0, 2, 1))  # N x HW x 48
        ram = ram.permute(0, 2, 1).reshape(n, 48, h, w)
        y = F.softplus(self.mlp(head)) + 0.1
        max_depth, widths = y[:, 0:1], y[:, 1:]
        return max_depth, widths / widths.sum(dim=1, keepdim=True), ram


class UDFNet(nn.Module):
    def __init__(self, n_bins=N_BINS):
        super().__init__()
        self.encoder = Encoder()
        self.decoder = Decoder()
        self.mViT = MiniVit(n_bins)
        self.conv_out = nn.Sequential(nn.Conv2d(48, n_bins, 1), nn.Softmax(dim=1))

    def forward(self, rgb, prior):
        d = self.decoder(self.encoder(rgb), prior)
        x = torch.cat([d, prior], dim=1)
        max_depth, widths, ram = self.mViT(x)
        edges = max_depth * F.pad(torch.cumsum(widths, dim=1), (1, 0), value=0.0)
        centers = 0.5 * (edges[:, :-1] + edges[:, 1:])
        p = self.conv_out(ram)
        return (p * centers[:, :, None, None]).sum(dim=1, keepdim=True), edges


# ---------------------------------------------------------------- objective (spec §4, train.py with infguidance)
def silog(pred, target, mask, lam=0.85, beta=10.0):
    d = torch.log(pred[mask] + 1e-10) - torch.log(target[mask] + 1e-10)
    return beta * torch.sqrt((d**2).mean() - lam * d.mean() ** 2)


def rmse(pred, target, mask):
    return torch.sqrt(((pred[mask] - target[mask]) ** 2).mean())


def chamfer(target, centers, mask):
    total = 0.0
    for i in range(target.shape[0]):
        t = target[i][mask[i]]
        tmax = torch.tensor([t.max().item()])
        t, c = t / tmax, centers[i] / tmax
        dist = (c[:, None] - t[None, :]) ** 2  # B x P
        total = total + dist.min(dim=1).values.mean() + dist.min(dim=0).values.mean()
    return 10.0 * total / target.shape[0]


def objective(pred, edges, target, mask):
    centers = 0.5 * (edges[:, :-1] + edges[:, 1:])
    inv = ~mask
    s = silog(pred, target, mask) + 0.02 * silog(pred, target, inv)
    l2 = rmse(pred, target, mask) + 0.02 * rmse(pred, target, inv)
    return 0.6 * s + 0.1 * chamfer(target, centers, mask) + 0.3 * l2


# ---------------------------------------------------------------- loading and checks
def load_model():
    model = UDFNet(N_BINS)
    state = torch.load(os.path.join(FIXTURES, "uw_1.pth"), map_location="cpu", weights_only=True)
    model.load_state_dict(state, strict=True)
    return model.eval()


def check_parity(model):
    fx = load_file(os.path.join(FIXTURES, "uw_1.safetensors"))
    with torch.inference_mode():
        pred, edges = model(fx["rgb"], fx["prior"])
        null, _ = model(fx["rgb"], torch.zeros_like(fx["prior"]))
    err = (pred - fx["prediction"]).abs().max().item()
    err_edges = (edges - fx["bin_edges"]).abs().max().item()
    err_null = (null - fx["prediction_nullprior"]).abs().max().item()
    print(f"parity: prediction {err:.2e} m, bin edges {err_edges:.2e} m, null prior {err_null:.2e} m (limit 1e-5)",
          file=sys.stderr)
    if not (err <= 1e-5 and err_edges <= 1e-5 and err_null <= 1e-5):
        sys.exit("parity check failed: this is not the reference computation")
    return fx


def check_train_step(model):
    """The one-step fixture's objective (dropout 0, spec §12.1b): same loss as the authors' code."""
    ts = load_file(os.path.join(FIXTURES, "train_step.safetensors"))
    model.train()
    for m in model.modules():
        if isinstance(m, nn.Dropout):
            m.p = 0.0
        if isinstance(m, nn.MultiheadAttention):
            m.dropout = 0.0  # the attention weights' dropout is a float, not a module
    pred, edges = model(ts["rgb"], ts["prior"])
    loss = objective(pred, edges, ts["target"], ts["mask"].bool()).item()
    ref = ts["loss_objective_train"].item()
    print(f"train objective {loss:.6f} vs fixture {ref:.6f}", file=sys.stderr)
    if not abs(loss - ref) <= 1e-4 * abs(ref):
        sys.exit("train-step check failed")
    return ts


def peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def timed(fn, warmup, iters):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), min(times), max(times)


def forward_fn(model, fx, mode):
    rgb, prior = fx["rgb"], fx["prior"]
    if mode == "eager":
        return lambda: model(rgb, prior)
    if mode == "channels_last":
        model = model.to(memory_format=torch.channels_last)
        rgb_cl, prior_cl = rgb.to(memory_format=torch.channels_last), prior.to(memory_format=torch.channels_last)
        return lambda: model(rgb_cl, prior_cl)
    if mode == "compile":
        compiled = torch.compile(model)
        return lambda: compiled(rgb, prior)
    if mode == "onnx":
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = torch.get_num_threads()
        opts.inter_op_num_threads = 1
        # The session keeps the model in memory, so the exported file goes with its folder (54 MB per run).
        with tempfile.TemporaryDirectory(prefix="udfnet-onnx-") as tmp:
            path = os.path.join(tmp, "udfnet.onnx")
            torch.onnx.export(model, (rgb, prior), path, input_names=["rgb", "prior"],
                              output_names=["depth", "edges"], opset_version=17, dynamo=False)
            sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        feeds = {"rgb": rgb.numpy(), "prior": prior.numpy()}
        out = sess.run(None, feeds)[0]
        err = abs(out - fx["prediction"].numpy()).max()
        print(f"onnx parity: prediction {err:.2e} m", file=sys.stderr)
        return lambda: sess.run(None, feeds)
    raise SystemExit(f"unknown mode {mode}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--what", choices=["forward", "train-step", "profile"], default="forward")
    ap.add_argument("--mode", choices=["eager", "channels_last", "compile", "onnx"], default="eager")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = load_model()
    fx = check_parity(model)
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "?")
    if args.what == "forward":
        fn = forward_fn(model, fx, args.mode)
        with torch.inference_mode():
            med, lo, hi = timed(fn, args.warmup, args.iters)
        print(f"| PyTorch {torch.__version__} {args.mode} forward | {args.threads} | {med:.3f} s | {lo:.3f} s | "
              f"{hi:.3f} s | {peak_rss_mib():.0f} MiB | {cpu} |")
    elif args.what == "train-step":
        ts = check_train_step(model)
        model = load_model().train()  # fresh weights, dropout 0.1 as in train.py
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        mask = ts["mask"].bool()

        def step():
            pred, edges = model(ts["rgb"], ts["prior"])
            loss = objective(pred, edges, ts["target"], mask)
            opt.zero_grad()
            loss.backward()
            opt.step()

        med, lo, hi = timed(step, 1, args.iters)
        print(f"| PyTorch {torch.__version__} train step (batch 2) | {args.threads} | {med:.2f} s | {lo:.2f} s | "
              f"{hi:.2f} s | {peak_rss_mib():.0f} MiB | {cpu} |")
    else:
        from torch.profiler import ProfilerActivity, profile

        with torch.inference_mode():
            for _ in range(2):
                model(fx["rgb"], fx["prior"])
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                model(fx["rgb"], fx["prior"])
        print("## forward (eval, batch 1)")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
        ts = load_file(os.path.join(FIXTURES, "train_step.safetensors"))
        model = load_model().train()
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        mask = ts["mask"].bool()
        for i in range(2):
            with profile(activities=[ProfilerActivity.CPU]) if i == 1 else _Null() as prof:
                pred, edges = model(ts["rgb"], ts["prior"])
                loss = objective(pred, edges, ts["target"], mask)
                opt.zero_grad()
                loss.backward()
                opt.step()
        print("## train step (batch 2)")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))


class _Null:
    def __enter__(self):
        return None

    def __exit__(self, *a):
        return False


if __name__ == "__main__":
    main()
