"""The detectors of `odip_agent::detect` rebuilt in PyTorch, timed on the CPU (a peer, not a test).

Issue 4 asks for "the same architecture in PyTorch on the CPU beside" odip's
`detect_bench`. This script mirrors the default `DetectorConfig` layer for layer:

* trunk: 3x3 s2 stem (3 -> 32), 3x3 s2 (32 -> 64), residual block at stride 4,
  3x3 s2 (64 -> 128), residual block at stride 8; GroupNorm(8) + ReLU after every
  convolution (no conv bias), the residual added before the second ReLU;
* few-shot head: background attenuation (1x1 score conv, softmax over positions,
  `F + 0.1 g`), cross-image spatial attention (linear to 64, layer norm, sinusoidal
  position encoding, mean-centred; softmax(q k^T / 8) v averaged over the shots),
  fusion `[q | att | q * att]` -> 1x1 ConvNorm, CenterNet head (3x3 ConvNorm tower,
  1x1 out conv to 1 + 4 channels, heat prior -2.19);
* conventional: the trunk, a residual neck and a head of `classes + 4` channels;
* the training step of `detect_bench` (`TrainConfig::default()`): one 256^2 query,
  one positive and one negative episode of 3 supports (64^2) each, the query's
  features repeated per episode; the conventional detector on batches of 2; the
  CenterNet focal + L1 loss; AdamW (decay on weights of rank >= 2 only).

The images and boxes are random (the time does not depend on them). The FLOP counts
are `DetectorConfig::fsod_forward_flops` / `conventional_forward_flops` ported to
Python (training = 3x forward, as `detect_bench` counts), so that the GFLOP/s of the
two are comparable figure for figure.

    python bench/torch_detector.py [--size 256] [--steps 10] [--threads 2] [--json OUT]

It needs PyTorch (`pip install torch numpy` in a venv; the PyPI wheel runs on the CPU).
`bash bench/detector_peer.sh` runs it and `detect_bench` in turn and prints the ratios.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

WIDTHS = (32, 64, 128)
ATTN = 64
GROUPS = 8
SUPPORT = 64
STRIDE = 8
SHOTS = 3
HEAT_PRIOR = -2.19


def trunk_flops(size: int) -> float:
    w0, w1, w2 = WIDTHS
    conv = lambda hw, cin, cout, k: 2.0 * hw * cin * k * k * cout  # noqa: E731
    s = float(size)
    return (
        conv((s / 2) ** 2, 3, w0, 3)
        + conv((s / 4) ** 2, w0, w1, 3)
        + 2 * conv((s / 4) ** 2, w1, w1, 3)
        + conv((s / 8) ** 2, w1, w2, 3)
        + 2 * conv((s / 8) ** 2, w2, w2, 3)
    )


def head_flops(size: int, outputs: int) -> float:
    lq = (size // STRIDE) ** 2
    c = WIDTHS[2]
    return 2.0 * lq * (9 * c * c + c * outputs)


def fsod_forward_flops(size: int, shots: int, episodes: int) -> float:
    lq, ls = (size // STRIDE) ** 2, (SUPPORT // STRIDE) ** 2
    c, d = WIDTHS[2], ATTN
    n = shots * episodes
    attn = 2.0 * (lq * c * d + n / episodes * ls * c * d) + 2.0 * n / episodes * lq * ls * (d + c)
    per_episode = attn + 2.0 * lq * 3 * c * c + head_flops(size, 1)
    return trunk_flops(size) + n * trunk_flops(SUPPORT) + episodes * per_episode


def conventional_forward_flops(size: int, classes: int) -> float:
    lq = (size // STRIDE) ** 2
    c = WIDTHS[2]
    return trunk_flops(size) + 2 * 2.0 * lq * 9 * c * c + head_flops(size, classes + 4)


class ConvNorm(nn.Module):
    def __init__(self, cin: int, cout: int, k: int, stride: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)
        self.norm = nn.GroupNorm(GROUPS, cout, eps=1e-5)

    def forward(self, x, residual=None, relu=True):
        y = self.norm(self.conv(x))
        if residual is not None:
            y = y + residual
        return F.relu(y) if relu else y


class Residual(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.a, self.b = ConvNorm(c, c, 3, 1), ConvNorm(c, c, 3, 1)

    def forward(self, x):
        return self.b(self.a(x), residual=x)


class Trunk(nn.Module):
    def __init__(self):
        super().__init__()
        w0, w1, w2 = WIDTHS
        self.stem1, self.stem2 = ConvNorm(3, w0, 3, 2), ConvNorm(w0, w1, 3, 2)
        self.res4, self.down8, self.res8 = Residual(w1), ConvNorm(w1, w2, 3, 2), Residual(w2)

    def forward(self, x):
        return self.res8(self.down8(self.res4(self.stem2(self.stem1(x)))))


class CenterHead(nn.Module):
    def __init__(self, c: int, classes: int):
        super().__init__()
        self.tower = ConvNorm(c, c, 3, 1)
        self.out = nn.Conv2d(c, classes + 4, 1)
        prior = torch.zeros(classes + 4)
        prior[:classes] = HEAT_PRIOR
        self.register_buffer("prior", prior.view(1, -1, 1, 1))

    def forward(self, x):
        return self.out(self.tower(x)) + self.prior


def position_encoding(h: int, w: int, dim: int) -> torch.Tensor:
    q = dim // 4
    ys = (torch.arange(h, dtype=torch.float32) + 0.5) / h * math.tau
    xs = (torch.arange(w, dtype=torch.float32) + 0.5) / w * math.tau
    f = 8.0 / 10000.0 ** (torch.arange(q, dtype=torch.float32) / q)
    py = ys[:, None, None] * f  # (h, 1, q)
    px = xs[None, :, None] * f  # (1, w, q)
    rows = torch.stack([py.sin(), py.cos()], -1).reshape(h, 1, 2 * q).expand(h, w, 2 * q)
    cols = torch.stack([px.sin(), px.cos()], -1).reshape(1, w, 2 * q).expand(h, w, 2 * q)
    return torch.cat([rows, cols], -1).reshape(h * w, dim)


class FewShotDetector(nn.Module):
    def __init__(self, size: int):
        super().__init__()
        c = WIDTHS[2]
        self.trunk = Trunk()
        self.ba_score = nn.Conv2d(c, 1, 1)
        self.q = nn.Linear(c, ATTN, bias=False)
        self.k = nn.Linear(c, ATTN, bias=False)
        self.q_norm, self.k_norm = nn.LayerNorm(ATTN), nn.LayerNorm(ATTN)
        self.fuse = ConvNorm(3 * c, c, 1, 1)
        self.head = CenterHead(c, 1)
        self.register_buffer("pe_q", position_encoding(size // STRIDE, size // STRIDE, ATTN))
        self.register_buffer("pe_s", position_encoding(SUPPORT // STRIDE, SUPPORT // STRIDE, ATTN))

    def support_features(self, s):
        f = self.trunk(s)
        n, c, h, w = f.shape
        a = torch.softmax(self.ba_score(f).reshape(n, 1, h * w), -1)
        g = (f.reshape(n, c, h * w) * a).sum(-1)
        return f + 0.1 * g.reshape(n, c, 1, 1)

    def embed(self, f, lin, norm, pe):
        n, c, h, w = f.shape
        e = norm(lin(f.reshape(n, c, h * w).transpose(1, 2))) + pe
        return e - e.mean(1, keepdim=True)

    def head_forward(self, qf, sf, shots: int):
        b, c, hq, wq = qf.shape
        _, _, hs, ws = sf.shape
        q = self.embed(qf, self.q, self.q_norm, self.pe_q).unsqueeze(1)  # (B, 1, Lq, d)
        k = self.embed(sf, self.k, self.k_norm, self.pe_s).reshape(b, shots, hs * ws, ATTN)
        a = torch.softmax(q @ k.transpose(2, 3) / math.sqrt(ATTN), -1)  # (B, k, Lq, Ls)
        v = sf.reshape(b, shots, c, hs * ws).transpose(2, 3)
        att = (a @ v).mean(1).transpose(1, 2).reshape(b, c, hq, wq)
        return self.head(self.fuse(torch.cat([qf, att, qf * att], 1)))


class Detector(nn.Module):
    def __init__(self, classes: int):
        super().__init__()
        c = WIDTHS[2]
        self.trunk, self.neck, self.head = Trunk(), Residual(c), CenterHead(c, classes)

    def forward(self, x):
        return self.head(self.neck(self.trunk(x)))


def targets(batch: int, classes: int, h: int, w: int, gen: torch.Generator):
    """Random CenterNet targets: a few Gaussian peaks an image, their offsets and sizes."""
    heat = torch.zeros(batch, classes, h, w)
    reg = torch.zeros(batch, 4, h, w)
    mask = torch.zeros(batch, 1, h, w)
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    for b in range(batch):
        for _ in range(5):
            cls = int(torch.randint(classes, (1,), generator=gen))
            iy, ix = (int(v) for v in torch.randint(h, (2,), generator=gen))
            g = torch.exp(-((yy - iy) ** 2 + (xx - ix) ** 2) / 2.0)
            heat[b, cls] = torch.maximum(heat[b, cls], g)
            heat[b, cls, iy, ix] = 1.0
            mask[b, 0, iy, ix] = 1.0
            reg[b, :, iy, ix] = torch.rand(4, generator=gen)
    return heat, reg, mask


def center_loss(out, heat, reg_t, mask, classes: int):
    logits, reg = out[:, :classes], out[:, classes:]
    p = torch.sigmoid(logits)
    log_p, log_1mp = -F.softplus(-logits), -F.softplus(logits)
    pos = (heat == 1).float()
    n = max(float(mask.sum()), 1.0)
    focal = ((1 - p) ** 2 * log_p * pos + p**2 * log_1mp * (1 - heat) ** 4 * (1 - pos)).sum() * (-1.0 / n)
    l1 = (reg - reg_t).abs() * mask
    return focal + l1[:, :2].sum() / n + 0.5 * l1[:, 2:].sum() / n


def adamw(model: nn.Module, lr: float = 1e-3):
    decay = [p for p in model.parameters() if p.dim() >= 2]
    plain = [p for p in model.parameters() if p.dim() < 2]
    return torch.optim.AdamW([{"params": decay, "weight_decay": 1e-4}, {"params": plain, "weight_decay": 0.0}], lr=lr)


def timed(fn, steps: int) -> float:
    """Seconds a call, over `steps` calls from the first (`detect_bench` times its first,
    cold step too)."""
    t = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - t) / steps


def bench(size: int, steps: int, classes: int = 12, categories: int = 4) -> dict:
    """`classes`: the conventional head's categories (`detect_bench` gives it every
    category of the dataset's list, 12 for `odip dataset finetune`); `categories`: the
    few-shot heads run per inference image (those with support crops, 4 there)."""
    gen = torch.Generator().manual_seed(0)
    h = size // STRIDE
    episodes = 2  # one positive, one negative (detect_bench's TrainConfig::default())

    fsod = FewShotDetector(size)
    opt = adamw(fsod)
    query = torch.rand(1, 3, size, size, generator=gen)
    supports = torch.rand(SHOTS * episodes, 3, SUPPORT, SUPPORT, generator=gen)
    heat, reg, mask = targets(episodes, 1, h, h, gen)
    heat[1].zero_()  # the negative episode has no boxes
    mask[1].zero_()

    def fsod_step():
        qf = fsod.trunk(query).expand(episodes, -1, -1, -1)
        out = fsod.head_forward(qf, fsod.support_features(supports), SHOTS)
        loss = center_loss(out, heat, reg, mask, 1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    fsod_s = timed(fsod_step, steps)

    conv = Detector(classes)
    copt = adamw(conv)
    batch = torch.rand(2, 3, size, size, generator=gen)
    cheat, creg, cmask = targets(2, classes, h, h, gen)

    def conv_step():
        loss = center_loss(conv(batch), cheat, creg, cmask, classes)
        copt.zero_grad(set_to_none=True)
        loss.backward()
        copt.step()

    conv_s = timed(conv_step, steps)

    # inference as odip_agent::detect::evaluate runs it: per test image the query's trunk
    # once, then per category the trunk and attenuation of its 3 supports and the head
    with torch.no_grad():
        crops = torch.rand(SHOTS * categories, 3, SUPPORT, SUPPORT, generator=gen)
        one = torch.rand(1, 3, size, size, generator=gen)

        def fsod_infer():
            qf = fsod.trunk(one)
            for c in range(categories):
                fsod.head_forward(qf, fsod.support_features(crops[c * SHOTS : (c + 1) * SHOTS]), SHOTS)

        fsod_inf_s = timed(fsod_infer, steps)
        conv_inf_s = timed(lambda: conv(one), steps)

    fsod_fwd = fsod_forward_flops(size, SHOTS, episodes)
    conv_fwd = conventional_forward_flops(size, classes)
    fsod_inf_flops = trunk_flops(size) + categories * (fsod_forward_flops(size, SHOTS, 1) - trunk_flops(size))
    return {
        "fsod_train_images_per_s": 1.0 / fsod_s,
        "fsod_train_gflops": 3.0 * fsod_fwd / fsod_s / 1e9,
        "conv_train_images_per_s": 2.0 / conv_s,
        "conv_train_gflops": 3.0 * conv_fwd * 2.0 / conv_s / 1e9,
        "fsod_infer_images_per_s": 1.0 / fsod_inf_s,
        "fsod_infer_gflops": fsod_inf_flops / fsod_inf_s / 1e9,
        "conv_infer_images_per_s": 1.0 / conv_inf_s,
        "conv_infer_gflops": conv_fwd / conv_inf_s / 1e9,
        "fsod_forward_gflop_per_step": fsod_fwd / 1e9,
        "conv_forward_gflop_per_image": conv_fwd / 1e9,
    }


def load_safetensors(path: str) -> dict:
    """A safetensors file of f32 tensors, read without the `safetensors` package."""
    import struct

    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    out = {}
    for name, meta in header.items():
        if name == "__metadata__":
            continue
        assert meta["dtype"] == "F32", (name, meta["dtype"])
        a, b = meta["data_offsets"]
        out[name] = torch.frombuffer(bytearray(data[a:b]), dtype=torch.float32).reshape(meta["shape"])
    return out


def parity(model: str, folder: str) -> dict:
    """The shipped `f_0` in the mirror against odip's own detections of the same image.

    `folder` holds `query.npy` (256x256x3 uint8), `supports.npy` (3x64x64x3 uint8) and
    `odip.json` (`odip.detect.load(model).predict(query, supports)`), written by
    `bench/detector_peer.sh`. Returns the largest score and box differences over odip's
    top detections, each matched to the mirror's detection at the same peak.
    """
    import numpy as np

    w = load_safetensors(model + ".safetensors")
    net = FewShotDetector(256)
    state = dict(w)
    state["q.weight"], state["k.weight"] = state.pop("cisa.q.weight").T, state.pop("cisa.k.weight").T
    for a, b in [("cisa.q_norm", "q_norm"), ("cisa.k_norm", "k_norm"), ("ba.score", "ba_score")]:
        for p in ("weight", "bias"):
            state[f"{b}.{p}"] = state.pop(f"{a}.{p}")
    missing, unexpected = net.load_state_dict(state, strict=False)
    assert not unexpected and all(m in ("head.prior", "pe_q", "pe_s") for m in missing), (missing, unexpected)
    norm = lambda a: (torch.from_numpy(a).float().permute(0, 3, 1, 2) / 255.0 - 0.5) / 0.25  # noqa: E731
    q = norm(np.load(f"{folder}/query.npy")[None])
    s = norm(np.load(f"{folder}/supports.npy"))
    with torch.no_grad():
        out = net.head_forward(net.trunk(q), net.support_features(s), s.shape[0])[0]
    heat = torch.sigmoid(out[0])
    peaks = (heat == F.max_pool2d(heat[None, None], 3, 1, 1)[0, 0]) & (heat >= 0.01)
    ref = json.load(open(f"{folder}/odip.json"))[:20]
    score_diff, box_diff = 0.0, 0.0
    for d in ref:
        x, y, bw, bh = d["bbox"]
        iy, ix = int((y + bh / 2) // STRIDE), int((x + bw / 2) // STRIDE)
        # the peak cell: odip's centre is the cell plus its offset, so look around it
        cells = [(iy + dy, ix + dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if 0 <= iy + dy < 32 and 0 <= ix + dx < 32 and peaks[iy + dy, ix + dx]]
        best = None
        for cy, cx in cells:
            ox, oy = float(out[1, cy, cx]), float(out[2, cy, cx])
            sw, sh = math.exp(max(-6, min(6, float(out[3, cy, cx])))) * STRIDE, math.exp(max(-6, min(6, float(out[4, cy, cx])))) * STRIDE
            ccx, ccy = (cx + ox) * STRIDE, (cy + oy) * STRIDE
            box = [max(ccx - sw / 2, 0), max(ccy - sh / 2, 0), min(ccx + sw / 2, 256), min(ccy + sh / 2, 256)]
            diff = max(abs(a - b) for a, b in zip(box, [x, y, x + bw, y + bh]))
            cand = (abs(float(heat[cy, cx]) - d["score"]), diff)
            best = cand if best is None or cand < best else best
        assert best is not None, f"no peak of the mirror near odip's detection {d}"
        score_diff, box_diff = max(score_diff, best[0]), max(box_diff, best[1])
    return {"detections_compared": len(ref), "max_score_diff": score_diff, "max_box_diff_px": box_diff, "top_score": ref[0]["score"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parity", nargs=2, metavar=("MODEL", "DIR"), help="check the mirror against odip's detections and exit")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    if a.parity:
        print(json.dumps(parity(*a.parity), indent=1))
        return
    torch.manual_seed(0)
    res = {"torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability(), "threads": a.threads, "size": a.size, "steps": a.steps}
    res.update(bench(a.size, a.steps))
    text = json.dumps(res, indent=1)
    print(text)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
