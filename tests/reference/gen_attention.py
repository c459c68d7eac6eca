#!/usr/bin/env python3
"""Reference values for the transformer and matching ops of STTR-light, from PyTorch.

Run from the repository root with a Python that has torch and numpy (Debian: apt-get install python3-torch):
    /usr/bin/python3 tests/reference/gen_attention.py
Writes tests/reference/data/attention.safetensors, read by tests/kernels/test_attention.cpp.

The functions below restate the official STTR code (github.com/mli0603/stereo-transformer, branch sttr-light:
module/attention.py, module/transformer.py, module/pos_encoder.py, module/regression_head.py) in the same
formulation; in particular the attention projects the W x W gathered relative encodings (the official
index_select + F.linear), so the C++ test proves the gather trick (project 2W-1 encodings once) identical.
Inputs are float32 and stored; expected outputs and gradients are computed in float64 from them (except the sine
encoding, which is computed in float32 exactly as the official module does), so the tests compare against
double-precision references. Odd shapes on purpose: batch 2, H = 3, W = 13.
"""
import math
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(__file__))
import st_io  # noqa: E402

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
def pos_enc_official(w, num_pos_feats=128, temperature=10000):
    x_embed = torch.linspace(w - 1, -w + 1, 2 * w - 1, dtype=torch.float32)
    dim_t = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_t = temperature ** (2 * (dim_t // 2) / num_pos_feats)
    pos_x = x_embed[:, None] / dim_t
    return torch.stack((pos_x[:, 0::2].sin(), pos_x[:, 1::2].cos()), dim=2).flatten(1)


for w in (13, 64):
    put(f"posenc_w{w}", out=pos_enc_official(w))


# --- relative-position multi-head attention, the official W x W formulation --------------------------------------------
def mha_official(query, key, value, pos_enc, pos_indexes, attn_mask, in_w, in_b, out_w, out_b, nhead):
    """query/key/value [W, B, C] (official layout), pos_enc [2W-1, C]; returns (v_o [W, B, C], raw [B, W, W])."""
    w, bsz, c = query.shape
    hd = c // nhead
    if torch.equal(query, key) and torch.equal(key, value):
        q, k, v = F.linear(query, in_w, in_b).chunk(3, dim=-1)
    else:
        q = F.linear(query, in_w[:c], in_b[:c])
        k, v = F.linear(key, in_w[c:], in_b[c:]).chunk(2, dim=-1)
    pe = torch.index_select(pos_enc, 0, pos_indexes).view(w, w, -1)  # W x W' x C, offset i - j
    q_r, k_r = F.linear(pe, in_w[: 2 * c], in_b[: 2 * c]).chunk(2, dim=-1)
    scaling = float(hd) ** -0.5
    q = q * scaling
    q_r = q_r * scaling
    q = q.contiguous().view(w, bsz, nhead, hd)
    k = k.contiguous().view(w, bsz, nhead, hd)
    v = v.contiguous().view(w, bsz, nhead, hd)
    q_r = q_r.contiguous().view(w, w, nhead, hd)
    k_r = k_r.contiguous().view(w, w, nhead, hd)
    attn = torch.einsum("wnec,vnec->newv", q, k)
    attn = attn + torch.einsum("wnec,wvec->newv", q, k_r) + torch.einsum("vnec,wvec->newv", k, q_r)
    if attn_mask is not None:
        attn = attn + attn_mask[None, None]
    raw = attn
    attn = F.softmax(attn, dim=-1)
    v_o = torch.bmm(attn.view(bsz * nhead, w, w), v.permute(1, 2, 0, 3).reshape(bsz * nhead, w, hd))
    v_o = v_o.reshape(bsz, nhead, w, hd).permute(2, 0, 1, 3).reshape(w, bsz, c)
    v_o = F.linear(v_o, out_w, out_b)
    return v_o, raw.sum(dim=1)


C, E, Bseq = 32, 4, 6  # 6 sequences = batch 2 x H 3; head_dim 8
params = dict(in_w=torch.randn(3 * C, C) * 0.25, in_b=torch.randn(3 * C) * 0.25, out_w=torch.randn(C, C) * 0.25,
              out_b=torch.randn(C) * 0.25)
put("attn", **params)
pos32 = pos_enc_official(W, C)
put("attn", pos=pos32)
pos_indexes = (torch.linspace(W - 1, 0, W).view(W, 1) + torch.linspace(0, W - 1, W).view(1, W)).view(-1).long()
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
    v_o, raw = mha_official(qo, kvo, kvo, pos, pos_indexes, amask, P["in_w"], P["in_b"], P["out_w"], P["out_b"], E)
    res = v_o.permute(1, 0, 2)
    # both outputs get an upstream gradient; at masked (-inf) raw entries it flows on to the logits, as in PyTorch
    torch.autograd.backward([res, raw], [g_out.double(), g_raw.double()])
    put(f"attn_{case}", q=q_in, kv=kv_in, g_out=g_out, g_raw=g_raw, out=res, raw=raw, grad_q=Q.grad,
        grad_in_w=P["in_w"].grad, grad_in_b=P["in_b"].grad, grad_out_w=P["out_w"].grad, grad_out_b=P["out_b"].grad)
    if case != "self":
        put(f"attn_{case}", grad_kv=KV.grad)


# --- optimal transport with dustbins (RegressionHead._optimal_transport / _sinkhorn) ---------------------------------
def optimal_transport_official(attn, phi, iters):
    bs, h, w, _ = attn.shape
    marginal = torch.cat([torch.ones([w]), torch.tensor([w]).float()]) / (2 * w)
    log_mu = marginal.log().to(attn.dtype).expand(bs, h, w + 1)
    log_nu = marginal.log().to(attn.dtype).expand(bs, h, w + 1)
    sim = torch.cat([attn, phi.expand(bs, h, w, 1)], -1)
    sim = torch.cat([sim, phi.expand(bs, h, 1, w + 1)], -2)
    u, v = torch.zeros_like(log_mu), torch.zeros_like(log_nu)
    for _ in range(iters):
        v = log_nu - torch.logsumexp(sim + u.unsqueeze(3), dim=2)
        u = log_mu - torch.logsumexp(sim + v.unsqueeze(2), dim=3)
    ot = sim + u.unsqueeze(3) + v.unsqueeze(2)
    return (ot + torch.log(torch.tensor([2.0 * w], dtype=attn.dtype))).exp()


for name, masked in (("ot_masked", True), ("ot", False)):
    a = torch.randn(2, 3, W, W) * 2
    if masked:
        a = a + mask[None, None]
    phi = torch.tensor(0.37)
    g = torch.randn(2, 3, W + 1, W + 1)
    A, PH = leaf64(a), leaf64(phi)
    y = optimal_transport_official(A, PH, 10)
    y.backward(g.double())
    put(name, attn=a, phi=phi, g=g, out=y, grad_attn=A.grad, grad_phi=PH.grad)


# --- argmax-window disparity regression (RegressionHead._compute_low_res_disp / _compute_low_res_occ) ----------------
def low_res_disp_official(attn_weight, occ_mask):
    w = attn_weight.shape[-1]
    pos_r = torch.linspace(0, w - 1, w, dtype=attn_weight.dtype)[None, None, None, :]
    pos_l = torch.linspace(0, w - 1, w, dtype=attn_weight.dtype)[None, None, :, None]
    pos = pos_l - pos_r
    pos[pos < 0] = 0
    high = torch.argmax(attn_weight, dim=-1)
    rng = torch.stack([high - 1, high, high + 1], dim=-1)
    pad = F.pad(attn_weight, [1, 1], value=0.0)
    rw = torch.gather(pad, -1, rng + 1)
    norm = rw.sum(-1, keepdim=True)
    if occ_mask is None:
        norm[norm < 0.1] = 1.0
    else:
        norm[occ_mask, :] = 1.0
    rw = rw / norm
    pos_rw = torch.gather(F.pad(pos, [1, 1]).expand_as(pad), -1, rng + 1)
    return (rw * pos_rw).sum(-1), (1.0 - norm).squeeze(-1)


plan = torch.rand(2, 3, W + 1, W + 1) ** 4  # peaked rows
plan[0, 1, 4] *= 0.05  # low window mass: norm < 0.1 (replaced by 1 without a mask)
plan[1, 2, 9] *= 0.05
plan[0, 0, 0, 0] = 0.9  # argmax at the left border
plan[1, 0, 5, W - 1] = 0.95  # argmax at the right border
occ = torch.rand(2, 3, W) < 0.3
for name, m in (("disp", None), ("disp_mask", occ)):
    Pn = leaf64(plan)
    d, o = low_res_disp_official(Pn[..., :-1, :-1], m)
    d = d * 4.0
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
st_io.save(dst, out, {"generator": "tests/reference/gen_attention.py", "torch": torch.__version__})
print(f"wrote {dst}: {len(out)} tensors, {os.path.getsize(dst)} bytes")
