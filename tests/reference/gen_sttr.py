#!/usr/bin/env python3
"""Reference values for the STTR-light model (nets/sttr.h): our own PyTorch re-implementation of the official model
(mli0603/stereo-transformer, branch sttr-light), written from docs/sttr.md and the official code's behaviour, as
plain functions over a name -> tensor dict with the official state_dict names; the layer-level pieces (relative
attention, optimal transport, disparity regression, losses) are torch_refs.py's. It needs only torch and numpy (no
torchvision, no official code). benchmarks/compare_pytorch.py imports this model for its whole-step timings.

Run from the repository root (Debian: apt-get install python3-torch):
    /usr/bin/python3 tests/reference/gen_sttr.py                 # writes tests/reference/data/sttr.safetensors
    /usr/bin/python3 tests/reference/gen_sttr.py --full OUT.safetensors   # every gradient in full, not committed
    /usr/bin/python3 tests/reference/gen_sttr.py --left L.png --right R.png --disparity GT.pfm --occlusion OCC.png \
        --weights W.safetensors --full OUT.safetensors                # the same for any pair and weights

The weights are the seeded official-style initialisation that `endodepth init-weights --model sttr-light --seed S`
writes (the same counter-based generator, see sttr_init() below and nets/sttr_weights.cpp), so the fixture stores no
weights. The stereo pair is procedural (a textured surface seen by a rectified rig, 128 x 136 so that the width is
not a multiple of 16). Stored: the pair and GT, the eval-mode outputs (disparity, occlusion, low-res disparity and
occlusion) computed in float64, the train-mode losses in float64, and for every parameter its float64 gradient on a
fixed subset of at most 1024 elements (indices k * n // m), the full gradient's norm, and the error of the same model
run in float32 (norm of the difference over the norm, whole tensor; err32 for the plain run, err32max the largest
over it and two runs on inputs perturbed at float32 rounding level): the C++ test accepts max(1e-3, 3 x err32max).
"""
import argparse
import math
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import st_io  # noqa: E402  (tools/st_io.py)
from torch_refs import (low_res_disp_official, mha_official, optimal_transport_official,  # noqa: E402
                        pos_enc_official, pos_indexes, sttr_losses)

MASK64 = (1 << 64) - 1
C = 128
HEADS = 4
LAYERS = 6


# --- the seeded initialisation (identical to nets/sttr_weights.cpp) ------------------------------------------------

def _splitmix(z):
    z = (z + np.uint64(0x9E3779B97F4A7C15)).astype(np.uint64)
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)).astype(np.uint64)
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)).astype(np.uint64)
    return z ^ (z >> np.uint64(31))


def _key(seed, name):
    h = 0xcbf29ce484222325
    for c in name.encode():
        h ^= c
        h = (h * 0x100000001b3) & MASK64
    s = int(_splitmix(np.array([seed], dtype=np.uint64))[0])
    return int(_splitmix(np.array([h ^ s], dtype=np.uint64))[0])


def _unit(r):
    return (r >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def init_uniform(seed, name, n):
    k = np.uint64(_key(seed, name))
    with np.errstate(over="ignore"):
        return _unit(_splitmix(k + np.arange(n, dtype=np.uint64)))


def init_normal(seed, name, n):
    k = np.uint64(_key(seed, name))
    i = np.arange(n, dtype=np.uint64)
    with np.errstate(over="ignore"):
        u1 = _unit(_splitmix(k + np.uint64(2) * i))
        u2 = _unit(_splitmix(k + np.uint64(2) * i + np.uint64(1)))
    return np.sqrt(-2.0 * np.log(1.0 - u1)) * np.cos(6.283185307179586 * u2)


def param_shapes():
    """Official state_dict parameter names and shapes (buffers excluded), and the BatchNorm module names."""
    p, bns = {}, []

    def conv(name, cin, cout, k, bias=False):
        p[name + ".weight"] = (cout, cin, k, k)
        if bias:
            p[name + ".bias"] = (cout,)

    def bn(name, c):
        p[name + ".weight"] = (c,)
        p[name + ".bias"] = (c,)
        bns.append(name)

    def wn(name, cin, cout):
        p[name + ".weight_g"] = (cout, 1, 1, 1)
        p[name + ".weight_v"] = (cout, cin, 3, 3)
        p[name + ".bias"] = (cout,)

    for i, (a, b) in enumerate([(3, 16), (16, 16), (16, 32)]):
        conv(f"backbone.in_conv.{3 * i}", a, b, 3)
        bn(f"backbone.in_conv.{3 * i + 1}", b)
    for name, inp, planes in [("resblock_1", 32, 64), ("resblock_2", 64, 128)]:
        for blk in range(3):
            pre = f"backbone.{name}.{blk}"
            conv(pre + ".conv1", inp if blk == 0 else planes, planes, 3)
            bn(pre + ".bn1", planes)
            conv(pre + ".conv2", planes, planes, 3)
            bn(pre + ".bn2", planes)
            if blk == 0:
                conv(pre + ".downsample.0", inp, planes, 1)
                bn(pre + ".downsample.1", planes)
    for b in range(1, 5):
        conv(f"backbone.branch{b}.1", 128, 32, 1)
        bn(f"backbone.branch{b}.2", 32)

    def dense(pre, cin):
        for l in range(4):
            c = cin + 16 * l
            bn(f"{pre}.denselayer{l + 1}.norm1", c)
            conv(f"{pre}.denselayer{l + 1}.conv1", c, 64, 1)
            bn(f"{pre}.denselayer{l + 1}.norm2", 64)
            conv(f"{pre}.denselayer{l + 1}.conv2", 64, 16, 3)

    dense("tokenizer.bottle_neck", 128)
    for i, skip in enumerate([128, 64]):
        p[f"tokenizer.up.{i}.convTrans.weight"] = (64, 64, 3, 3)
        p[f"tokenizer.up.{i}.convTrans.bias"] = (64,)
        dense(f"tokenizer.dense_block.{i}", 64 + skip)

    def mha(pre):
        p[pre + ".in_proj_weight"] = (3 * C, C)
        p[pre + ".in_proj_bias"] = (3 * C,)
        p[pre + ".out_proj.weight"] = (C, C)
        p[pre + ".out_proj.bias"] = (C,)

    def ln(pre):
        p[pre + ".weight"] = (C,)
        p[pre + ".bias"] = (C,)

    for l in range(LAYERS):
        mha(f"transformer.self_attn_layers.{l}.self_attn")
        ln(f"transformer.self_attn_layers.{l}.norm1")
    for l in range(LAYERS):
        mha(f"transformer.cross_attn_layers.{l}.cross_attn")
        ln(f"transformer.cross_attn_layers.{l}.norm1")
        ln(f"transformer.cross_attn_layers.{l}.norm2")
    ln("transformer.norm")
    p["regression_head.phi"] = ()
    cal = "regression_head.cal"
    conv(cal + ".in_conv", 4, 16, 3, bias=True)
    for b in range(8):
        wn(f"{cal}.layers.{b}.module.0", 17, 64)
        wn(f"{cal}.layers.{b}.module.2", 64, 16)
    conv(cal + ".out_conv", 16, 1, 3, bias=True)
    for i, cin in [(0, 4), (1, 16), (3, 16), (4, 16)]:
        wn(f"{cal}.occ_head.{i}", cin, 16)
    conv(cal + ".occ_head.6", 16, 1, 3, bias=True)
    return p, bns


def sttr_init(seed):
    """The official _reset_parameters in distribution (see nets/sttr.h initSttrWeights), float32 numpy arrays."""
    shapes, _ = param_shapes()
    out = {}
    for name, s in shapes.items():
        n = int(np.prod(s)) if s else 1
        if name.endswith(".weight_g"):
            continue
        if name.endswith(".weight_v"):
            v = (2 * init_uniform(seed, name, n) - 1) * (1.0 / math.sqrt(n // s[0]))
        elif ".convTrans." in name:
            ws = shapes[name.rsplit(".", 1)[0] + ".weight"]
            v = (2 * init_uniform(seed, name, n) - 1) * (1.0 / math.sqrt(ws[1] * ws[2] * ws[3]))
        elif name.endswith("in_proj_weight"):
            v = (2 * init_uniform(seed, name, n) - 1) * math.sqrt(6.0 / (s[0] + s[1]))
        elif name.endswith("out_proj.weight"):
            v = (2 * init_uniform(seed, name, n) - 1) * (1.0 / math.sqrt(s[1]))
        elif len(s) == 4 and name.endswith(".weight"):
            v = init_normal(seed, name, n) * math.sqrt(2.0 / (s[0] * s[2] * s[3]))
        elif len(s) == 1 and name.endswith(".weight"):
            v = np.ones(n)
        else:
            v = np.zeros(n)
        out[name] = v.astype(np.float32).reshape(s)
    for name, s in shapes.items():
        if name.endswith(".weight_g"):
            v = out[name[:-2] + "_v"].astype(np.float64).reshape(s[0], -1)
            out[name] = np.sqrt((v * v).sum(1)).astype(np.float32).reshape(s)
    return out


# --- the model, as functions of P (name -> tensor) -----------------------------------------------------------------

def bn(P, name, x):
    return F.batch_norm(x, None, None, P[name + ".weight"], P[name + ".bias"], training=True, eps=1e-5)


def conv(P, name, x, stride=1, pad=0):
    return F.conv2d(x, P[name + ".weight"], P.get(name + ".bias"), stride, pad)


def wn_conv(P, name, x):
    v, g = P[name + ".weight_v"], P[name + ".weight_g"]
    w = v * (g / v.flatten(1).norm(dim=1).view(-1, 1, 1, 1))
    return F.conv2d(x, w, P[name + ".bias"], 1, 1)


def basic_block(P, pre, x, stride):
    out = F.relu(bn(P, pre + ".bn1", conv(P, pre + ".conv1", x, stride, 1)))
    out = bn(P, pre + ".bn2", conv(P, pre + ".conv2", out, 1, 1))
    idn = bn(P, pre + ".downsample.1", conv(P, pre + ".downsample.0", x, stride)) if stride != 1 else x
    return F.relu(out + idn)


def backbone(P, x):
    h, w = x.shape[-2:]
    y = x
    for i in range(3):
        y = F.relu(bn(P, f"backbone.in_conv.{3 * i + 1}", conv(P, f"backbone.in_conv.{3 * i}", y, 2 if i == 0 else 1, 1)))
    o1 = y
    for b in range(3):
        o1 = basic_block(P, f"backbone.resblock_1.{b}", o1, 2 if b == 0 else 1)
    o2 = o1
    for b in range(3):
        o2 = basic_block(P, f"backbone.resblock_2.{b}", o2, 2 if b == 0 else 1)
    hs, ws = math.ceil(h / 16), math.ceil(w / 16)
    spp = []
    for b, k in zip(range(1, 5), [16, 8, 4, 2]):
        s = F.relu(bn(P, f"backbone.branch{b}.2", conv(P, f"backbone.branch{b}.1", F.avg_pool2d(o2, k, k))))
        spp.append(F.interpolate(s, size=(hs, ws), mode="bilinear", align_corners=False))
    return [o1, o2, torch.cat(spp, 1)]


def dense_block(P, pre, x):
    feats = [x]
    for l in range(1, 5):
        z = torch.cat(feats, 1)
        z = conv(P, f"{pre}.denselayer{l}.conv1", F.relu(bn(P, f"{pre}.denselayer{l}.norm1", z)))
        z = conv(P, f"{pre}.denselayer{l}.conv2", F.relu(bn(P, f"{pre}.denselayer{l}.norm2", z)), 1, 1)
        feats.append(z)
    return torch.cat(feats, 1)


def tokenizer(P, feats):
    f = feats[::-1]
    out = dense_block(P, "tokenizer.bottle_neck", f[0])[:, -64:]
    for i in range(2):
        skip = f[i + 1]
        up = F.conv_transpose2d(out, P[f"tokenizer.up.{i}.convTrans.weight"], P[f"tokenizer.up.{i}.convTrans.bias"], 2)
        th, tw = skip.shape[-2:]
        oy, ox = (up.shape[2] - th) // 2, (up.shape[3] - tw) // 2
        up = up[:, :, oy:oy + th, ox:ox + tw]
        out = dense_block(P, f"tokenizer.dense_block.{i}", torch.cat([up, skip], 1))
        out = out[:, -(C if i == 1 else 64):]
    return out


def attention(P, pre, query, kv, pos, pos_idx, mask=None):
    """The relative multi-head attention of module `pre`: query, kv [W, B, C]; pos [2W-1, C] -> (out, raw)."""
    return mha_official(query, kv, kv, pos, pos_idx, mask, P[pre + ".in_proj_weight"], P[pre + ".in_proj_bias"],
                        P[pre + ".out_proj.weight"], P[pre + ".out_proj.bias"], HEADS)


def ln(P, name, x):
    return F.layer_norm(x, (C,), P[name + ".weight"], P[name + ".bias"], 1e-5)


def transformer(P, fl, fr, pos):
    n, c, h, w = fl.shape
    fl = fl.permute(1, 3, 2, 0).flatten(2).permute(1, 2, 0)  # [W, HN, C]
    fr = fr.permute(1, 3, 2, 0).flatten(2).permute(1, 2, 0)
    idx = pos_indexes(w)
    pos_flip = torch.flip(pos, [0])
    feat = torch.cat([fl, fr], 1)
    hn = n * h
    raw = None
    for l in range(LAYERS):
        f2 = ln(P, f"transformer.self_attn_layers.{l}.norm1", feat)
        feat = feat + attention(P, f"transformer.self_attn_layers.{l}.self_attn", f2, f2, pos, idx)[0]
        pre = f"transformer.cross_attn_layers.{l}"
        L, R = feat[:, :hn], feat[:, hn:]
        L2, R2 = ln(P, pre + ".norm1", L), ln(P, pre + ".norm1", R)
        R = R + attention(P, pre + ".cross_attn", R2, L2, pos_flip, idx)[0]
        mask = None
        if l == LAYERS - 1:
            mask = torch.triu(torch.ones(w, w, dtype=fl.dtype), diagonal=1)
            mask[mask == 1] = float("-inf")
        R2 = ln(P, pre + ".norm2", R)
        o, raw = attention(P, pre + ".cross_attn", L2, R2, pos, idx, mask)
        feat = torch.cat([L + o, R], 1)
    return raw.view(h, n, w, w).permute(1, 0, 2, 3)  # [N, H, W, W]


def cal(P, disp, occ, img):
    pre = "regression_head.cal"
    feat = conv(P, pre + ".in_conv", torch.cat([disp, img], 1), 1, 1)
    for b in range(8):
        z = F.relu(wn_conv(P, f"{pre}.layers.{b}.module.0", torch.cat([disp, feat], 1)))
        feat = feat + wn_conv(P, f"{pre}.layers.{b}.module.2", z)
    d = disp + conv(P, pre + ".out_conv", feat, 1, 1)
    o = wn_conv(P, pre + ".occ_head.1", wn_conv(P, pre + ".occ_head.0", torch.cat([occ, img], 1)))
    o = wn_conv(P, pre + ".occ_head.4", wn_conv(P, pre + ".occ_head.3", F.relu(o)))
    return d, torch.sigmoid(conv(P, pre + ".occ_head.6", F.relu(o), 1, 1))


def sttr(P, left, right, occ_mask=None):
    """Forward of the official model; occ_mask [N, H, W] bool (training) or None (inference rule)."""
    n, _, h, w = left.shape
    tokens = tokenizer(P, backbone(P, torch.cat([left, right], 0)))
    pos = pos_enc_official(math.ceil(w / 4), C).to(left.dtype)
    raw = transformer(P, tokens[:n], tokens[n:], pos)
    ot = optimal_transport_official(raw, P["regression_head.phi"])
    occ_low_mask = None if occ_mask is None else occ_mask[:, ::4, ::4]
    d_low, norm = low_res_disp_official(ot[..., :-1, :-1], occ_low_mask)
    occ_low = 1.0 - norm
    d_attn = d_low * 4.0
    d_up = F.interpolate(d_attn[:, None], size=(h, w), mode="nearest")
    o_up = F.interpolate(occ_low[:, None], size=(h, w), mode="nearest")
    m, s = d_up.mean(), d_up.std() + 1e-6
    dn, occ = cal(P, (d_up - m) / s, (o_up - 0.5) / 0.5, left)
    return {"disp": (dn * s + m).squeeze(1), "occ": occ.squeeze(1), "disp_low": d_attn, "occ_low": occ_low,
            "attn_ot": ot}


def losses(out, disp, occ, occ_r):
    """The official Criterion (weights 1) on the model's outputs: rr, l1_raw, l1, occ_be and aggregated."""
    ls = sttr_losses(out["attn_ot"], out["disp_low"], out["disp"], out["occ"], disp, occ, occ_r)
    return {k: ls[k] for k in ("rr", "l1_raw", "l1", "occ_be", "aggregated")}


# --- data ------------------------------------------------------------------------------------------------------------

def normalize(img):
    """albumentations normalize as the official loader: (v - 255 mean) * (1 / (255 std)), float32; img HxWx3 u8."""
    mean = np.array([0.485, 0.456, 0.406], dtype=np.float32) * 255.0
    inv = np.reciprocal(np.array([0.229, 0.224, 0.225], dtype=np.float32) * 255.0)
    x = (img.astype(np.float32) - mean) * inv
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]


def procedural_pair(h=128, w=136, seed=3):
    """A textured smooth surface seen by a rectified rig: left, right (u8 RGB), left GT disparity (0 where the
    left pixel is occluded, as the official datasets), left / right occlusion masks."""
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    disp = 6.0 + 5.0 * np.sin(xs / 23.0 + 0.7) * np.cos(ys / 31.0) + 3.0 * (ys / h)
    blobs = rng.normal(size=(24, 5))

    def texture(u, v):
        t = np.zeros(u.shape + (3,))
        for k in range(24):
            cx, cy = (blobs[k, 0] * 0.5 + 0.5) * w, (blobs[k, 1] * 0.5 + 0.5) * h
            r = 6 + 10 * abs(blobs[k, 2])
            g = np.exp(-((u - cx) ** 2 + (v - cy) ** 2) / (2 * r * r))
            t += g[..., None] * (0.5 + 0.5 * np.tanh(blobs[k, 2:5]))[None, None]
        t += 0.25 * (np.sin(u * 0.9 + v * 0.4)[..., None] * np.array([0.6, 0.2, 0.3]))
        t += 0.15 * np.sin(u * 0.31 - v * 0.77)[..., None]
        return t

    left = texture(xs, ys)
    right = texture(xs + disp, ys)  # right pixel x sees the surface point of left pixel x + d
    noise = rng.normal(scale=0.01, size=(2, h, w, 3))
    to8 = lambda t: np.clip((t - t.min()) / (t.max() - t.min()) * 230 + 10, 0, 255).astype(np.uint8)
    l8, r8 = to8(left + noise[0]), to8(right + noise[1])
    occ = (xs - disp) < 0
    occ_r = (xs + disp) >= w
    gt = np.where(occ, 0.0, disp).astype(np.float32)
    return l8, r8, gt, occ, occ_r


def read_pfm(path):
    with open(path, "rb") as f:
        kind = f.readline().strip()
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        a = np.fromfile(f, dtype="<f4" if scale < 0 else ">f4").reshape(h, w, 3 if kind == b"PF" else 1)
    return np.flipud(a[..., 0]).astype(np.float32)


def read_png(path, gray=False):
    from PIL import Image  # python3-pil
    im = Image.open(path)
    return np.asarray(im.convert("L" if gray else "RGB"))


# --- main --------------------------------------------------------------------------------------------------------

def run(P_np, left, right, gt, occ, occ_r, dtype):
    P = {k: torch.tensor(v, dtype=dtype, requires_grad=True) for k, v in P_np.items()}
    L, R = left.to(dtype), right.to(dtype)
    with torch.no_grad():
        ev = sttr(P, L, R, None)
    out = sttr(P, L, R, torch.from_numpy(occ)[None])
    ls = losses(out, torch.from_numpy(gt)[None].to(dtype), torch.from_numpy(occ)[None], torch.from_numpy(occ_r)[None])
    ls["aggregated"].backward()
    grads = {k: (p.grad if p.grad is not None else torch.zeros_like(p)).detach().double().numpy() for k, p in P.items()}
    return ev, {k: float(v) for k, v in ls.items()}, grads


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "data", "sttr.safetensors"))
    ap.add_argument("--full", help="also write every full float64 gradient and the outputs here")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--weights", help="a safetensors weight file instead of the seeded initialisation")
    ap.add_argument("--left")
    ap.add_argument("--right")
    ap.add_argument("--disparity")
    ap.add_argument("--occlusion")
    ap.add_argument("--f32-runs", type=int, default=3, help="float32 runs that estimate its own error")
    args = ap.parse_args()
    torch.set_num_threads(2)

    shapes, bns = param_shapes()
    if args.weights:
        W = st_io.load(args.weights)
        P_np = {k: np.asarray(W[k], dtype=np.float32).reshape(shapes[k]) for k in shapes}
    else:
        P_np = sttr_init(args.seed)
    print("parameters:", sum(v.size for v in P_np.values()))
    if args.left:
        l8, r8 = read_png(args.left), read_png(args.right)
        gt = read_pfm(args.disparity) if args.disparity else np.zeros(l8.shape[:2], np.float32)
        gt = np.where(np.isfinite(gt) & (gt > 0), gt, 0).astype(np.float32)
        occ = read_png(args.occlusion, gray=True) != 0 if args.occlusion else np.zeros(gt.shape, bool)
        occ_r = np.zeros(gt.shape, bool)
    else:
        l8, r8, gt, occ, occ_r = procedural_pair()
    left, right = normalize(l8), normalize(r8)

    ev64, ls64, g64 = run(P_np, left, right, gt, occ, occ_r, torch.float64)
    ev32, ls32, g32 = run(P_np, left, right, gt, occ, occ_r, torch.float32)
    # The float32 model's error is rounding noise amplified by ill-conditioned layers (BatchNorm over the 1x1 and
    # 2x2 pyramid-pooling maps): a single float32 run samples it. Further float32 runs on inputs perturbed at the
    # float32 rounding level (relative 2^-24) sample it again; err32max is the largest per tensor over all runs.
    g32_runs = [g32]
    gen = torch.Generator().manual_seed(11)
    for _ in range(args.f32_runs - 1):
        pl = left * (1 + 2.0 ** -24 * torch.randn(left.shape, generator=gen))
        pr = right * (1 + 2.0 ** -24 * torch.randn(right.shape, generator=gen))
        g32_runs.append(run(P_np, pl.float(), pr.float(), gt, occ, occ_r, torch.float32)[2])
    print("losses f64:", ls64)
    print("losses f32:", ls32)
    d64, d32 = ev64["disp"].numpy(), ev32["disp"].double().numpy()
    print("eval disparity: float32 vs float64, share within 0.01 px: %.4f" % np.mean(np.abs(d64 - d32) <= 0.01))

    out = {"left": l8, "right": r8, "gt_disp": gt, "occ": occ.astype(np.uint8), "occ_right": occ_r.astype(np.uint8)}
    for k in ["disp", "occ", "disp_low", "occ_low"]:
        out["eval/" + k] = ev64[k][0].numpy().astype(np.float32)
        out["eval32/" + k] = ev32[k][0].numpy().astype(np.float32)
    for k, v in ls64.items():
        out["loss/" + k] = np.array([v], dtype=np.float64)
        out["loss32/" + k] = np.array([ls32[k]], dtype=np.float64)
    for k in shapes:
        out["init/" + k] = P_np[k].ravel()[:8]
    worst = []
    for k in shapes:
        a, b = g64[k].ravel(), g32[k].ravel()
        n = a.size
        m = min(n, 1024)
        idx = (np.arange(m, dtype=np.int64) * n) // m
        norm = np.linalg.norm(a)
        err32 = np.linalg.norm(a - b) / norm if norm > 0 else 0.0
        out["grad/" + k] = a[idx].astype(np.float32)
        out["gradnorm/" + k] = np.array([norm], dtype=np.float64)
        out["gradnorm32/" + k] = np.array([np.linalg.norm(b)], dtype=np.float64)
        out["err32/" + k] = np.array([err32], dtype=np.float64)
        errs = [np.linalg.norm(a - r[k].ravel()) / norm if norm > 0 else 0.0 for r in g32_runs]
        out["err32max/" + k] = np.array([max(errs)], dtype=np.float64)
        worst.append((err32, k))
    worst.sort(reverse=True)
    print("largest float32 gradient errors:", worst[:5])
    st_io.save(args.out, out, {"seed": args.seed, "parameters": sum(v.size for v in P_np.values()),
                               "batchnorms": len(bns)}, atleast_1d=True)
    print("wrote", args.out, os.path.getsize(args.out), "bytes")
    if args.full:
        full = {"grad/" + k: v.astype(np.float32) for k, v in g64.items()}
        full.update({"grad32/" + k: v.astype(np.float32) for k, v in g32.items()})
        for k in ["disp", "occ", "disp_low", "occ_low"]:
            full["eval/" + k] = ev64[k][0].numpy().astype(np.float32)
        st_io.save(args.full, full, atleast_1d=True)
        print("wrote", args.full)


if __name__ == "__main__":
    main()
