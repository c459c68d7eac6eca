#!/usr/bin/env python3
"""Reference values for the transformer and matching ops of STTR-light, from PyTorch.

Run from the repository root with a Python that has torch and numpy (Debian: apt-get install python3-torch):
    /usr/bin/python3 tests/reference/gen_attention.py
Writes tests/reference/data/attention.safetensors, read by tests/kernels/test_attention.cpp.

The STTR functions (torch_refs.py, shared with benchmarks/compare_pytorch.py) restate the official code
(github.com/mli0603/stereo-transformer, branch sttr-light: module/attention.py, module/transformer.py,
module/pos_encoder.py, module/regression_head.py) in the same formulation; in particular the attention projects the
W x W gathered relative encodings (the official index_select + F.linear), so the C++ test proves the gather trick
(project 2W-1 encodings once) identical. The optimal transport here takes log(2W) in float64 (the official code:
float32, promoted), as this fixture was first made; with float32 most stored OT values move by about one float32
rounding step.
Inputs are float32 and stored; expected outputs and gradients are computed in float64 from them (except the sine
encoding, which is computed in float32 exactly as the official module does), so the tests compare against
double-precision references. Odd shapes on purpose: batch 2, H = 3, W = 13.
"""
import os
import sys

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import st_io  # noqa: E402  (tools/st_io.py)
from torch_refs import (low_res_disp_official, mha_official, optimal_transport_official,  # noqa: E402
                        pos_enc_official, pos_indexes)

torch.manual_seed(0)
out = {}


def put(prefix, **kw):
    for k, v in kw.items():
        t = v.detach() if isinstance(v, torch.Tensor) else torch.as_tensor(v)
        out[f"{prefix}.{k}"] = t.to(torch.float32).clone().numpy()


def leaf64(t):
    return t.detach().clone().double().requires_grad_(True)


# --- linear: x [2, 13, 9] -> [2, 13, 5] ------------------------------------------------------------------------------
x, wt, b, g = torch.randn(2, 13, 9), torch.randn(5, 9), torch.randn(5), torch.randn(2, 13, 5)
X, Wt, B_ = leaf64(x), leaf64(wt), leaf64(b)
y = F.linear(X, Wt, B_)
y.backward(g.double())
put("linear", x=x, w=wt, b=b, g=g, out=y, grad_x=X.grad, grad_w=Wt.grad, grad_b=B_.grad)

# --- LayerNorm over C = 20 (affine, eps 1e-5) ------------------------------------------------------------------------
x, gam, bet, g = torch.randn(2, 13, 20) * 2 + 0.5, torch.randn(20), torch.randn(20), torch.randn(2, 13, 20)
X, Gm, Bt = leaf64(x), leaf64(gam), leaf64(bet)
y = F.layer_norm(X, (20,), Gm, Bt, eps=1e-5)
y.backward(g.double())
put("layernorm", x=x, gamma=gam, beta=bet, g=g, out=y, grad_x=X.grad, grad_gamma=Gm.grad, grad_beta=Bt.grad)

# --- softmax along the last axis, with the last layer's additive -inf mask (triu, diagonal 1) -------------------------
W = 13
mask = torch.triu(torch.ones(W, W), diagonal=1)
mask[mask == 1] = float("-inf")
x, g = torch.randn(2, 3, W, W) * 3, torch.randn(2, 3, W, W)
X = leaf64(x)
y = F.softmax(X + mask.double()[None, None], dim=-1)
y.backward(g.double())
put("softmax_mask", x=x, mask=mask, g=g, out=y, grad_x=X.grad)
x, g = torch.randn(6, 11) * 2, torch.randn(6, 11)
X = leaf64(x)
y = F.softmax(X, dim=-1)
y.backward(g.double())
put("softmax", x=x, g=g, out=y, grad_x=X.grad)

# --- logsumexp along an axis (some -inf entries, no all -inf slice) ----------------------------------------------------
x = torch.randn(2, 5, 13) * 3
x[0, 1, 2] = float("-inf")
x[1, 4, 0] = float("-inf")
for axis in (1, 2):
    X = leaf64(x)
    y = torch.logsumexp(X, dim=axis)
    g = torch.randn(y.shape)
    y.backward(g.double())
    put(f"logsumexp_axis{axis}", x=x, g=g, out=y, grad_x=X.grad)


# --- sine relative position encoding (PositionEncodingSine1DRelative, normalize=False), float32 as the official ----
for w in (13, 64):
    put(f"posenc_w{w}", out=pos_enc_official(w))


# --- relative-position multi-head attention, the official W x W formulation --------------------------------------------
C, E, Bseq = 32, 4, 6  # 6 sequences = batch 2 x H 3; head_dim 8
params = dict(in_w=torch.randn(3 * C, C) * 0.25, in_b=torch.randn(3 * C) * 0.25, out_w=torch.randn(C, C) * 0.25,
              out_b=torch.randn(C) * 0.25)
put("attn", **params)
pos32 = pos_enc_official(W, C)
put("attn", pos=pos32)
pos_idx = pos_indexes(W)
for case in ("self", "cross_flip", "cross_last"):
    q_in = torch.randn(Bseq, W, C)  # our layout [B, W, C]
    kv_in = q_in if case == "self" else torch.randn(Bseq, W, C)
    g_out, g_raw = torch.randn(Bseq, W, C), torch.randn(Bseq, W, W)
    P = {k: leaf64(v) for k, v in params.items()}
    Q = leaf64(q_in)
    KV = Q if case == "self" else leaf64(kv_in)
    qo, kvo = Q.permute(1, 0, 2), KV.permute(1, 0, 2)  # official [W, B, C]
    pos = pos32.double()
    if case == "cross_flip":
        pos = torch.flip(pos, [0])
    amask = mask.double() if case == "cross_last" else None
    v_o, raw = mha_official(qo, kvo, kvo, pos, pos_idx, amask, P["in_w"], P["in_b"], P["out_w"], P["out_b"], E)
    res = v_o.permute(1, 0, 2)
    # both outputs get an upstream gradient; at masked (-inf) raw entries it flows on to the logits, as in PyTorch
    torch.autograd.backward([res, raw], [g_out.double(), g_raw.double()])
    put(f"attn_{case}", q=q_in, kv=kv_in, g_out=g_out, g_raw=g_raw, out=res, raw=raw, grad_q=Q.grad,
        grad_in_w=P["in_w"].grad, grad_in_b=P["in_b"].grad, grad_out_w=P["out_w"].grad, grad_out_b=P["out_b"].grad)
    if case != "self":
        put(f"attn_{case}", grad_kv=KV.grad)


# --- optimal transport with dustbins (RegressionHead._optimal_transport / _sinkhorn) ---------------------------------
for name, masked in (("ot_masked", True), ("ot", False)):
    a = torch.randn(2, 3, W, W) * 2
    if masked:
        a = a + mask[None, None]
    phi = torch.tensor(0.37)
    g = torch.randn(2, 3, W + 1, W + 1)
    A, PH = leaf64(a), leaf64(phi)
    y = optimal_transport_official(A, PH, 10, log2w_dtype=A.dtype)  # log(2W) in float64: as the fixture was made
    y.backward(g.double())
    put(name, attn=a, phi=phi, g=g, out=y, grad_attn=A.grad, grad_phi=PH.grad)


# --- argmax-window disparity regression (RegressionHead._compute_low_res_disp / _compute_low_res_occ) ----------------
plan = torch.rand(2, 3, W + 1, W + 1) ** 4  # peaked rows
plan[0, 1, 4] *= 0.05  # low window mass: norm < 0.1 (replaced by 1 without a mask)
plan[1, 2, 9] *= 0.05
plan[0, 0, 0, 0] = 0.9  # argmax at the left border
plan[1, 0, 5, W - 1] = 0.95  # argmax at the right border
occ = torch.rand(2, 3, W) < 0.3
for name, m in (("disp", None), ("disp_mask", occ)):
    Pn = leaf64(plan)
    d, norm = low_res_disp_official(Pn[..., :-1, :-1], m)
    d, o = d * 4.0, 1.0 - norm
    gd, go = torch.randn(d.shape), torch.randn(o.shape)
    ((d * gd.double()).sum() + (o * go.double()).sum()).backward()
    put(name, plan=plan, g_disp=gd, g_occ=go, disp=d, occ=o, grad_plan=Pn.grad)
    if m is not None:
        put(name, mask=m)

# --- tensor-wide std (unbiased, as torch.std) and masked mean --------------------------------------------------------
x = torch.randn(2, 1, 13, 17) * 3 + 7
X = leaf64(x)
y = X.std()
y.backward(torch.tensor(0.7, dtype=torch.float64))
put("std", x=x, g=torch.tensor(0.7), out=y, grad_x=X.grad)
mk = torch.rand(2, 1, 13, 17) < 0.4
X = leaf64(x)
y = X[mk].mean()
y.backward(torch.tensor(-1.3, dtype=torch.float64))
put("masked_mean", x=x, mask=mk, g=torch.tensor(-1.3), out=y, grad_x=X.grad)

dst = os.path.join(os.path.dirname(__file__), "data", "attention.safetensors")
os.makedirs(os.path.dirname(dst), exist_ok=True)
st_io.save(dst, out, {"generator": "tests/reference/gen_attention.py", "torch": torch.__version__},
           atleast_1d=True)
print(f"wrote {dst}: {len(out)} tensors, {os.path.getsize(dst)} bytes")
