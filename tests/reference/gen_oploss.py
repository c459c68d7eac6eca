#!/usr/bin/env python3
"""Reference values for the OP loss (docs/oploss.md) and STTR's losses, from a straightforward PyTorch
implementation written from the specification (torch_refs.py: op_loss, sttr_losses; float64 on float32 inputs).

Run from the repository root with a Python that has torch and numpy:
    /usr/bin/python3 tests/reference/gen_oploss.py
Writes tests/reference/data/oploss.safetensors. Inputs are generated here and stored; the C++ tests (tests/loss/)
read inputs, expected losses and gradients from the file.
"""
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import st_io  # noqa: E402  (tools/st_io.py)
from torch_refs import op_loss, sttr_losses  # noqa: E402

torch.manual_seed(4)
rng = np.random.default_rng(4)
D = torch.float64
out = {}


def put(prefix, **kw):
    for k, v in kw.items():
        a = v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)
        out[f"{prefix}.{k}"] = a.astype(np.float32)


# --- OP loss -------------------------------------------------------------------------------------------------------

def smooth_field(B, H, W, lo, hi, terms=4):
    y = np.arange(H)[:, None]
    x = np.arange(W)[None, :]
    f = np.zeros((B, H, W))
    for b in range(B):
        for _ in range(terms):
            kx, ky = rng.uniform(0.05, 0.35, 2)
            ph = rng.uniform(0, 2 * math.pi)
            f[b] += rng.uniform(0.3, 1.0) * np.sin(kx * x + ky * y + ph)
    f = (f - f.min()) / (f.max() - f.min() + 1e-12)
    return lo + (hi - lo) * f


def op_case(name, B, H, W, K, opts, holes=True):
    gt = smooth_field(B, H, W, 45.0, 120.0) + 8.0 * (np.arange(W)[None, None, :] / W)  # a slope as well
    pred = gt + smooth_field(B, H, W, -6.0, 6.0, terms=3) + rng.normal(0, 0.4, (B, H, W))
    if holes:
        m = rng.random((B, H, W)) < 0.06
        gt[m] = np.nan
        gt[:, 2:5, 3:7] = 0.0  # a block of invalid zeros
        gt[0, H - 3, W - 6] = -1.0  # a negative (invalid) value
        gt[0, 1, W - 2] = np.inf
    gt32 = torch.tensor(gt, dtype=torch.float32)
    pred32 = torch.tensor(pred, dtype=torch.float32)
    g = gt32.to(D)
    res = {}
    for key in ("op", "p2p", "n2n"):
        p = pred32.to(D).requires_grad_(True)
        r = op_loss(p, g, K, **opts)
        r[key].backward()
        res[key] = p.grad
    r = op_loss(pred32.to(D), g, K, **opts)
    put(name, pred=pred32, gt=gt32, K=np.array(K), opts=np.array([opts["alpha1"], opts["alpha2"], opts["beta"]]),
        op=r["op"], p2p=r["p2p"], n2n=r["n2n"], align=r["align"], smooth=r["smooth"], counts=r["counts"],
        grad_op=res["op"], grad_p2p=res["p2p"], grad_n2n=res["n2n"])


op_case("op_a", 1, 23, 31, (38.5, 41.0, 15.3, 11.7), dict(alpha1=1.0, alpha2=1.0, beta=0.1))
op_case("op_b", 2, 17, 19, (25.0, 24.0, 8.6, 9.2), dict(alpha1=0.7, alpha2=1.3, beta=0.25))
op_case("op_c", 1, 48, 64, (60.0, 60.0, 31.5, 23.5), dict(alpha1=1.0, alpha2=1.0, beta=0.1))

# --- STTR losses ---------------------------------------------------------------------------------------------------

def sttr_case(name, N, H, W, max_disp=-1.0, empty_sample=None):
    s = 4
    h, w = (H + s - 1) // s, (W + s - 1) // s
    logits = torch.randn(N, h, w + 1, w + 1, dtype=torch.float32) * 1.5
    attn = torch.softmax(logits, dim=-1) * 0.9 + 0.01
    x = torch.arange(W, dtype=torch.float32).view(1, 1, W)
    gt = (torch.rand(N, H, W) * 10.0 + 0.3)
    gt = torch.minimum(gt, x + 2.5)  # some targets below 0 (edge clamping), most inside
    occ_l = torch.rand(N, H, W) < 0.15
    occ_r = torch.rand(N, H, W) < 0.12
    gt[occ_l] = 0.0  # as the datasets do: occluded pixels have no disparity
    gt[torch.rand(N, H, W) < 0.08] = float("nan")
    gt[:, 0, 0] = 4.0  # integer target position (below 0: clamped to the edge)
    gt[:, 0, 8] = 4.0  # integer target position inside
    if empty_sample is not None:
        gt[empty_sample] = 0.0
    disp_low = gt[:, ::s, ::s].nan_to_num(0.0) + torch.randn(N, h, w) * 1.2
    disp = gt.nan_to_num(0.0) + torch.randn(N, H, W) * 1.5
    occ = torch.rand(N, H, W) * 0.98 + 0.01
    res = {}
    leaves = {}
    for key in ("aggregated", "rr", "l1_raw", "l1", "occ_be"):
        leaves = {k: v.to(D).requires_grad_(True) for k, v in dict(attn=attn, disp_low=disp_low, disp=disp, occ=occ).items()}
        r = sttr_losses(leaves["attn"], leaves["disp_low"], leaves["disp"], leaves["occ"], gt.to(D), occ_l, occ_r, s,
                        max_disp)
        if r[key].requires_grad:
            r[key].backward()
        res[key] = {k: (v.grad if v.grad is not None else torch.zeros_like(v)) for k, v in leaves.items()}
    r = sttr_losses(attn.to(D), disp_low.to(D), disp.to(D), occ.to(D), gt.to(D), occ_l, occ_r, s, max_disp)
    put(name, attn=attn, disp_low=disp_low, disp=disp, occ=occ, gt=gt, occ_l=occ_l.float(), occ_r=occ_r.float(),
        max_disp=np.float32(max_disp), rr=r["rr"], l1_raw=r["l1_raw"], l1=r["l1"], occ_be=r["occ_be"],
        total=r["aggregated"], counts=r["counts"])
    for k, v in res["aggregated"].items():
        out[f"{name}.grad_total.{k}"] = v.numpy().astype(np.float32)
    for key in ("rr", "l1_raw", "l1", "occ_be"):
        for k, v in res[key].items():
            out[f"{name}.grad_{key}.{k}"] = v.numpy().astype(np.float32)


sttr_case("sttr_a", 2, 13, 18)
sttr_case("sttr_b", 3, 9, 22, max_disp=8.0, empty_sample=1)

dst = os.path.join(os.path.dirname(__file__), "data", "oploss.safetensors")
os.makedirs(os.path.dirname(dst), exist_ok=True)
st_io.save(dst, out, {"generator": "tests/reference/gen_oploss.py", "torch": torch.__version__}, atleast_1d=True)
print(f"wrote {dst}: {len(out)} tensors, {os.path.getsize(dst)} bytes")
