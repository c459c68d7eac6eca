#!/usr/bin/env python3
"""Reference values for the OP loss (DESIGN.md section 6) and STTR's losses, from a straightforward PyTorch
implementation written from the specification (float64 on float32 inputs).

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
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(__file__))
import st_io  # noqa: E402

torch.manual_seed(4)
rng = np.random.default_rng(4)
D = torch.float64
out = {}


def put(prefix, **kw):
    for k, v in kw.items():
        a = v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)
        out[f"{prefix}.{k}"] = a.astype(np.float32)


# --- OP loss -------------------------------------------------------------------------------------------------------

def backproject(d, K):
    """d [B, H, W] -> P [B, 3, H, W] with P = d ((x - cx) / fx, (y - cy) / fy, 1)."""
    fx, fy, cx, cy = K
    _, H, W = d.shape
    x = torch.arange(W, dtype=D).view(1, 1, W)
    y = torch.arange(H, dtype=D).view(1, H, 1)
    return torch.stack([d * (x - cx) / fx, d * (y - cy) / fy, d], dim=1)


SX = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], dtype=D) / 8.0
SY = SX.t().contiguous()


def sobel_interior(P):
    """Correlation of every plane with Sx and Sy: [B, C, H-2, W-2] at the interior pixels."""
    B, C, H, W = P.shape
    x = P.reshape(B * C, 1, H, W)
    gx = F.conv2d(x, SX.view(1, 1, 3, 3)).reshape(B, C, H - 2, W - 2)
    gy = F.conv2d(x, SY.view(1, 1, 3, 3)).reshape(B, C, H - 2, W - 2)
    return gx, gy


def normals(d, K):
    gx, gy = sobel_interior(backproject(d, K))
    c = torch.cross(gx, gy, dim=1)
    return c / c.norm(dim=1, keepdim=True).clamp_min(1e-12)


def op_loss(pred, gt, K, alpha1=1.0, alpha2=1.0, beta=0.1):
    valid = torch.isfinite(gt) & (gt > 0)
    g = torch.where(valid, gt, torch.zeros_like(gt))
    # p2p
    diff = (backproject(pred, K) - backproject(g, K)).abs().sum(dim=1)
    nv_px = valid.sum()
    p2p = diff[valid].sum() / nv_px if nv_px > 0 else pred.sum() * 0
    # normal-valid: all 9 GT neighbours valid (interior only)
    vf = valid.to(D).unsqueeze(1)
    nvalid = (F.conv2d(vf, torch.ones(1, 1, 3, 3, dtype=D)) == 9).squeeze(1)  # [B, H-2, W-2]
    n_hat, n_gt = normals(pred, K), normals(g, K)
    align_all = 1.0 - (n_hat * n_gt).sum(dim=1)
    n_norm = nvalid.sum()
    align = align_all[nvalid].sum() / n_norm if n_norm > 0 else pred.sum() * 0
    ph = nvalid[:, :, :-1] & nvalid[:, :, 1:]
    pv = nvalid[:, :-1, :] & nvalid[:, 1:, :]
    sh = 1.0 - (n_hat[:, :, :, :-1] * n_hat[:, :, :, 1:]).sum(dim=1)
    sv = 1.0 - (n_hat[:, :, :-1, :] * n_hat[:, :, 1:, :]).sum(dim=1)
    n_pairs = ph.sum() + pv.sum()
    smooth = (sh[ph].sum() + sv[pv].sum()) / n_pairs if n_pairs > 0 else pred.sum() * 0
    n2n = align + beta * smooth
    op = alpha1 * p2p + alpha2 * n2n
    return dict(op=op, p2p=p2p, n2n=n2n, align=align, smooth=smooth,
                counts=torch.tensor([float(nv_px), float(n_norm), float(n_pairs)]))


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

EPS = 1e-6


def sample_1d(src, t):
    """Linear sampling along the last axis, edge value outside (as torch_1d_sample of the official code)."""
    n = src.shape[-1]
    il = torch.floor(t).long().clamp(0, n - 1)
    ir = torch.ceil(t).long().clamp(0, n - 1)
    wr = t - il
    wl = 1 - wr
    return torch.gather(src, -1, il.unsqueeze(-1)).squeeze(-1) * wl + torch.gather(src, -1, ir.unsqueeze(-1)).squeeze(-1) * wr


def sttr_losses(attn, disp_low, disp, occ, gt, occ_l, occ_r, s=4, max_disp=-1.0):
    valid = torch.isfinite(gt) & (gt > 0)
    if max_disp > 0:
        valid &= gt < max_disp
    keep = valid.flatten(1).any(1)  # samples without a valid pixel are skipped
    attn, disp_low, disp, occ = attn[keep], disp_low[keep], disp[keep], occ[keep]
    gt, occ_l, occ_r, valid = gt[keep], occ_l[keep], occ_r[keep], valid[keep]
    g = torch.where(valid, gt, torch.zeros_like(gt))
    w = disp_low.shape[-1]
    # rr
    pos = torch.arange(gt.shape[-1], dtype=D).view(1, 1, -1)
    target = ((pos - g) / s)[:, ::s, ::s]
    resp = sample_1d(attn[..., :-1, :-1], target)
    v_lo = valid[:, ::s, ::s]
    terms = [-torch.log(resp[v_lo] + EPS),
             -torch.log(attn[..., :-1, -1][occ_l[:, ::s, ::s]] + EPS),
             -torch.log(attn[..., -1, :-1][occ_r[:, ::s, ::s]] + EPS)]
    rr_all = torch.cat(terms)

    def mean(t):
        return t.mean() if t.numel() > 0 else t.sum() * 0

    rr = mean(rr_all)
    l1_raw = mean(F.smooth_l1_loss(disp_low[v_lo], g[:, ::s, ::s][v_lo], reduction="none"))
    l1 = mean(F.smooth_l1_loss(disp[valid], g[valid], reduction="none"))
    be = torch.cat([-torch.log(occ[occ_l] + EPS), -torch.log(1.0 - occ[valid] + EPS)])
    occ_be = mean(be)
    assert w == attn.shape[-1] - 1
    return dict(rr=rr, l1_raw=l1_raw, l1=l1, occ_be=occ_be, total=rr + l1_raw + l1 + occ_be,
                counts=torch.tensor([float(rr_all.numel()), float(v_lo.sum()), float(valid.sum()),
                                     float(be.numel())]))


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
    for key in ("total", "rr", "l1_raw", "l1", "occ_be"):
        leaves = {k: v.to(D).requires_grad_(True) for k, v in dict(attn=attn, disp_low=disp_low, disp=disp, occ=occ).items()}
        r = sttr_losses(leaves["attn"], leaves["disp_low"], leaves["disp"], leaves["occ"], gt.to(D), occ_l, occ_r, s,
                        max_disp)
        if r[key].requires_grad:
            r[key].backward()
        res[key] = {k: (v.grad if v.grad is not None else torch.zeros_like(v)) for k, v in leaves.items()}
    r = sttr_losses(attn.to(D), disp_low.to(D), disp.to(D), occ.to(D), gt.to(D), occ_l, occ_r, s, max_disp)
    put(name, attn=attn, disp_low=disp_low, disp=disp, occ=occ, gt=gt, occ_l=occ_l.float(), occ_r=occ_r.float(),
        max_disp=np.float32(max_disp), rr=r["rr"], l1_raw=r["l1_raw"], l1=r["l1"], occ_be=r["occ_be"],
        total=r["total"], counts=r["counts"])
    for k, v in res["total"].items():
        out[f"{name}.grad_total.{k}"] = v.numpy().astype(np.float32)
    for key in ("rr", "l1_raw", "l1", "occ_be"):
        for k, v in res[key].items():
            out[f"{name}.grad_{key}.{k}"] = v.numpy().astype(np.float32)


sttr_case("sttr_a", 2, 13, 18)
sttr_case("sttr_b", 3, 9, 22, max_disp=8.0, empty_sample=1)

dst = os.path.join(os.path.dirname(__file__), "data", "oploss.safetensors")
os.makedirs(os.path.dirname(dst), exist_ok=True)
st_io.save(dst, out, {"generator": "tests/reference/gen_oploss.py", "torch": torch.__version__})
print(f"wrote {dst}: {len(out)} tensors, {os.path.getsize(dst)} bytes")
