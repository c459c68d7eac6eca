"""PyTorch reference implementations shared by the fixture scripts (tests/reference/gen_*.py) and the PyTorch side
of benchmarks/compare_pytorch.py: one copy of each, so the fixtures and the timings use the same formulation.

The STTR pieces restate the official code (github.com/mli0603/stereo-transformer, branch sttr-light:
module/pos_encoder.py, module/attention.py, module/regression_head.py, module/loss.py, utilities/integration_tools.py)
operation for operation, as plain functions of tensors (no nn.Module, no official code needed). They work in the
dtype of their inputs: the fixtures run them in float64, the benchmark in float32. The OP loss follows docs/oploss.md.

Import: the gen_*.py scripts live next to this file (a script's folder is on sys.path); other scripts add
tests/reference to sys.path relative to their own file (see benchmarks/compare_pytorch.py).
"""
import torch
import torch.nn.functional as F


# --- STTR-light ------------------------------------------------------------------------------------------------------

def pos_enc_official(w, num_pos_feats=128, temperature=10000):
    """PositionEncodingSine1DRelative (normalize=False) for a feature width w: [2w - 1, num_pos_feats], always in
    float32, as the official module computes it."""
    x_embed = torch.linspace(w - 1, -w + 1, 2 * w - 1, dtype=torch.float32)
    dim_t = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_t = temperature ** (2 * (dim_t // 2) / num_pos_feats)
    pos_x = x_embed[:, None] / dim_t
    return torch.stack((pos_x[:, 0::2].sin(), pos_x[:, 1::2].cos()), dim=2).flatten(1)


def pos_indexes(w):
    """The official index of the relative encoding of (query i, key j) in the [2w - 1] table, flattened [w * w]."""
    return (torch.linspace(w - 1, 0, w).view(w, 1) + torch.linspace(0, w - 1, w).view(1, w)).view(-1).long()


def mha_official(query, key, value, pos_enc, pos_idx, attn_mask, in_w, in_b, out_w, out_b, nhead):
    """MultiheadAttentionRelative.forward in the official W x W formulation: the relative encodings are gathered to
    W x W (index_select) and projected there. query/key/value [W, B, C], pos_enc [2W - 1, C], attn_mask [W, W] or
    None. Self-attention (one projection) when query, key and value are equal, as the official torch.equal test.
    Returns (output [W, B, C], raw logits summed over the heads [B, W, W])."""
    w, bsz, c = query.shape
    hd = c // nhead
    if torch.equal(query, key) and torch.equal(key, value):
        q, k, v = F.linear(query, in_w, in_b).chunk(3, dim=-1)
    else:
        q = F.linear(query, in_w[:c], in_b[:c])
        k, v = F.linear(key, in_w[c:], in_b[c:]).chunk(2, dim=-1)
    pe = torch.index_select(pos_enc, 0, pos_idx).view(w, w, -1)  # W x W' x C, offset i - j
    q_r, k_r = F.linear(pe, in_w[: 2 * c], in_b[: 2 * c]).chunk(2, dim=-1)
    scaling = float(hd) ** -0.5
    q = (q * scaling).contiguous().view(w, bsz, nhead, hd)
    q_r = (q_r * scaling).contiguous().view(w, w, nhead, hd)
    k = k.contiguous().view(w, bsz, nhead, hd)
    v = v.contiguous().view(w, bsz, nhead, hd)
    k_r = k_r.contiguous().view(w, w, nhead, hd)
    attn = torch.einsum("wnec,vnec->newv", q, k)
    attn = attn + torch.einsum("wnec,wvec->newv", q, k_r) + torch.einsum("vnec,wvec->newv", k, q_r)
    if attn_mask is not None:
        attn = attn + attn_mask[None, None]
    raw = attn
    attn = F.softmax(attn, dim=-1)
    v_o = torch.bmm(attn.view(bsz * nhead, w, w), v.permute(1, 2, 0, 3).reshape(bsz * nhead, w, hd))
    v_o = v_o.reshape(bsz, nhead, w, hd).permute(2, 0, 1, 3).reshape(w, bsz, c)
    return F.linear(v_o, out_w, out_b), raw.sum(dim=1)


def optimal_transport_official(attn, phi, iters=10, log2w_dtype=torch.float32):
    """RegressionHead._optimal_transport / _sinkhorn: dustbin row and column of phi, marginals 1/(2W) per pixel and
    1/2 for the dustbin, `iters` log-space Sinkhorn iterations (v first, then u), exp(S + u + v + log 2W).
    attn [N, H, W, W] -> [N, H, W + 1, W + 1].

    As in the official code (`torch.log(torch.tensor([2.0 * w]))`), the marginals and log(2W) are computed in float32,
    torch's default dtype, and promoted to attn's dtype; for float32 inputs no other choice exists. log2w_dtype=
    attn.dtype takes log(2W) in attn's dtype instead: tests/reference/data/attention.safetensors was made so (in
    float64), and gen_attention.py passes it to regenerate that fixture bit for bit (with the float32 log(2W) most of
    its stored float32 plan values and gradients move by about one rounding step, up to 1.1e-7 of the largest)."""
    bs, h, w, _ = attn.shape
    marginal = torch.cat([torch.ones([w]), torch.tensor([w]).float()]) / (2 * w)
    log_mu = marginal.log().to(attn.dtype).expand(bs, h, w + 1)
    log_nu = log_mu
    sim = torch.cat([attn, phi.expand(bs, h, w, 1)], -1)
    sim = torch.cat([sim, phi.expand(bs, h, 1, w + 1)], -2)
    u, v = torch.zeros_like(log_mu), torch.zeros_like(log_nu)
    for _ in range(iters):
        v = log_nu - torch.logsumexp(sim + u.unsqueeze(3), dim=2)
        u = log_mu - torch.logsumexp(sim + v.unsqueeze(2), dim=3)
    log2w = torch.log(torch.tensor([2.0 * w], dtype=log2w_dtype)).to(attn.dtype)
    return (sim + u.unsqueeze(3) + v.unsqueeze(2) + log2w).exp()


def low_res_disp_official(attn_weight, occ_mask=None):
    """RegressionHead._compute_low_res_disp: the 3-pixel window around each row's argmax, renormalised (the window
    sum is replaced by 1 where occ_mask [N, H, W] is set, or, without a mask, where it is below 0.1).
    attn_weight [N, H, W, W] (the plan without dustbins) -> (disparity [N, H, W] in low-res pixels, window sum
    [N, H, W]; the official occlusion is 1 - window sum)."""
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
    return (rw * pos_rw).sum(-1), norm.squeeze(-1)


def sample_1d(src, t):
    """Linear sampling of src along its last axis at positions t (src's shape but the last axis), the edge value
    outside (torch_1d_sample, utilities/integration_tools.py)."""
    n = src.shape[-1]
    il = torch.floor(t).long().clamp(0, n - 1)
    ir = torch.ceil(t).long().clamp(0, n - 1)
    wr = t - il
    wl = 1 - wr
    return (torch.gather(src, -1, il.unsqueeze(-1)).squeeze(-1) * wl +
            torch.gather(src, -1, ir.unsqueeze(-1)).squeeze(-1) * wr)


EPS = 1e-6  # the official Criterion's epsilon inside the logs


def sttr_losses(attn, disp_low, disp, occ, gt, occ_l, occ_r, s=4, max_disp=-1.0):
    """The official Criterion (module/loss.py, weights 1) in gt's dtype: attn the plan [N, h, w + 1, w + 1] (with
    dustbins), disp_low [N, h, w] (full-resolution pixels), disp and occ (probabilities) [N, H, W], gt [N, H, W]
    (valid where finite, > 0 and, with max_disp > 0, below it), occ_l / occ_r [N, H, W] bool, s the downsampling.
    Samples without a valid pixel are left out. Returns a dict: rr, l1_raw, l1, occ_be, aggregated (their sum)
    and counts (rr terms, low-res valid pixels, valid pixels, occ_be terms)."""
    valid = torch.isfinite(gt) & (gt > 0)
    if max_disp > 0:
        valid &= gt < max_disp
    keep = valid.flatten(1).any(1)  # samples without a valid pixel are skipped
    attn, disp_low, disp, occ = attn[keep], disp_low[keep], disp[keep], occ[keep]
    gt, occ_l, occ_r, valid = gt[keep], occ_l[keep], occ_r[keep], valid[keep]
    g = torch.where(valid, gt, torch.zeros_like(gt))
    assert disp_low.shape[-1] == attn.shape[-1] - 1
    # rr: the plan at the GT match (linearly sampled), the dustbins at occluded pixels
    pos = torch.arange(gt.shape[-1], dtype=gt.dtype).view(1, 1, -1)
    target = ((pos - g) / s)[:, ::s, ::s]
    resp = sample_1d(attn[..., :-1, :-1], target)
    v_lo = valid[:, ::s, ::s]
    rr_all = torch.cat([-torch.log(resp[v_lo] + EPS),
                        -torch.log(attn[..., :-1, -1][occ_l[:, ::s, ::s]] + EPS),
                        -torch.log(attn[..., -1, :-1][occ_r[:, ::s, ::s]] + EPS)])

    def mean(t):
        return t.mean() if t.numel() > 0 else t.sum() * 0

    rr = mean(rr_all)
    l1_raw = mean(F.smooth_l1_loss(disp_low[v_lo], g[:, ::s, ::s][v_lo], reduction="none"))
    l1 = mean(F.smooth_l1_loss(disp[valid], g[valid], reduction="none"))
    be = torch.cat([-torch.log(occ[occ_l] + EPS), -torch.log(1.0 - occ[valid] + EPS)])
    occ_be = mean(be)
    return dict(rr=rr, l1_raw=l1_raw, l1=l1, occ_be=occ_be, aggregated=rr + l1_raw + l1 + occ_be,
                counts=torch.tensor([float(rr_all.numel()), float(v_lo.sum()), float(valid.sum()),
                                     float(be.numel())]))


# --- the OP loss (docs/oploss.md) --------------------------------------------------------------------------------

def backproject(d, K):
    """d [B, H, W] -> P [B, 3, H, W] with P = d ((x - cx) / fx, (y - cy) / fy, 1), in d's dtype."""
    fx, fy, cx, cy = K
    _, h, w = d.shape
    x = torch.arange(w, dtype=d.dtype).view(1, 1, w)
    y = torch.arange(h, dtype=d.dtype).view(1, h, 1)
    return torch.stack([d * (x - cx) / fx, d * (y - cy) / fy, d], dim=1)


def sobel_interior(p):
    """Correlation of every plane with Sx and Sy: [B, C, H-2, W-2] at the interior pixels."""
    b, c, h, w = p.shape
    sx = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], dtype=p.dtype) / 8.0
    sy = sx.t().contiguous()
    x = p.reshape(b * c, 1, h, w)
    gx = F.conv2d(x, sx.view(1, 1, 3, 3)).reshape(b, c, h - 2, w - 2)
    gy = F.conv2d(x, sy.view(1, 1, 3, 3)).reshape(b, c, h - 2, w - 2)
    return gx, gy


def normals(d, K):
    gx, gy = sobel_interior(backproject(d, K))
    c = torch.cross(gx, gy, dim=1)
    return c / c.norm(dim=1, keepdim=True).clamp_min(1e-12)


def op_loss(pred, gt, K, alpha1=1.0, alpha2=1.0, beta=0.1):
    """The OP loss and its parts on depth maps pred, gt [B, H, W] (in pred's dtype), intrinsics K = (fx, fy, cx, cy);
    a GT pixel counts when finite and > 0. Returns a dict: op, p2p, n2n, align, smooth and counts (valid pixels,
    normal-valid pixels, neighbour pairs)."""
    dt = pred.dtype
    valid = torch.isfinite(gt) & (gt > 0)
    g = torch.where(valid, gt, torch.zeros_like(gt))
    # p2p
    diff = (backproject(pred, K) - backproject(g, K)).abs().sum(dim=1)
    nv_px = valid.sum()
    p2p = diff[valid].sum() / nv_px if nv_px > 0 else pred.sum() * 0
    # normal-valid: all 9 GT neighbours valid (interior only)
    vf = valid.to(dt).unsqueeze(1)
    nvalid = (F.conv2d(vf, torch.ones(1, 1, 3, 3, dtype=dt)) == 9).squeeze(1)  # [B, H-2, W-2]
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
