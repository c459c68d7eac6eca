#!/usr/bin/env python3
"""Times the layers of STTR-light in PyTorch CPU next to endodepth_bench, same shapes and threads, and prints ratios.

    /usr/bin/python3 benchmarks/compare_pytorch.py                      # runs build/bin/endodepth_bench itself
    /usr/bin/python3 benchmarks/compare_pytorch.py --bench build-perf/bin/endodepth_bench --threads 2
    /usr/bin/python3 benchmarks/compare_pytorch.py --ours-json ours.json  # a saved --benchmark_format=json run
    /usr/bin/python3 benchmarks/compare_pytorch.py --only conv,gemm --repeat 7

Each comparison is a `Case`: a PyTorch callable (one forward or forward + backward, run `warmup` times, then timed
`repeat` times, median reported) and the name of the endodepth_bench benchmark timing the same computation. The
ratio printed is PyTorch's median time / ours (> 1: ours is faster). Whole STTR-light training and inference steps
are further cases: register them in `sttr_cases()` once a PyTorch reference model exists (tests/reference/gen_sttr.py
or similar); nothing here depends on it yet.

Needs torch (1.13 on the anchors' host: Debian's python3-torch) and numpy.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import torch
import torch.nn.functional as F


class Case:
    def __init__(self, key, title, ours, make, flops=None):
        self.key = key      # group name for --only (conv, attention, gemm, sttr, ...)
        self.title = title  # printed
        self.ours = ours    # endodepth_bench benchmark name (as Google Benchmark prints it)
        self.make = make    # () -> callable running one timed step in PyTorch
        self.flops = flops  # FLOP per step (for a GFLOP/s column), or None


def timeit(fn, warmup, repeat):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts)


# --- GEMM ---------------------------------------------------------------------------------------------------------
def gemm_case(n):
    def make():
        a, b = torch.randn(n, n), torch.randn(n, n)
        c = torch.empty(n, n)
        return lambda: torch.mm(a, b, out=c)
    return Case("gemm", f"GEMM {n}^3", f"BM_Gemm/{n}/real_time", make, 2.0 * n ** 3)


# --- conv2d 3x3 stride 1 pad 1, with bias --------------------------------------------------------------------------
def conv_case(n, cin, h, w, cout, backward):
    def make():
        x = torch.randn(n, cin, h, w, requires_grad=backward)
        wt = (torch.randn(cout, cin, 3, 3) / (9 * cin) ** 0.5).requires_grad_(backward)
        b = torch.randn(cout).requires_grad_(backward)
        g = torch.randn(n, cout, h, w)
        if not backward:
            def fwd():
                with torch.no_grad():
                    F.conv2d(x, wt, b, 1, 1)
            return fwd

        def step():
            x.grad = wt.grad = b.grad = None
            F.conv2d(x, wt, b, 1, 1).backward(g)
        return step
    flops = (3.0 if backward else 1.0) * 2.0 * n * cout * cin * 9 * h * w
    name = f"BM_Conv2d/N:{n}/Cin:{cin}/H:{h}/W:{w}/Cout:{cout}/bwd:{int(backward)}/real_time"
    what = "fwd+bwd" if backward else "fwd"
    return Case("conv", f"conv3x3 {cin}->{cout} on {n}x{cin}x{h}x{w} {what}", name, make, flops)


# --- relative-position multi-head attention (the official STTR-light formulation, W x W gathered encodings) ------
def pos_enc_official(w, num_pos_feats=128, temperature=10000):
    x_embed = torch.linspace(w - 1, -w + 1, 2 * w - 1, dtype=torch.float32)
    dim_t = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_t = temperature ** (2 * (dim_t // 2) / num_pos_feats)
    pos_x = x_embed[:, None] / dim_t
    return torch.stack((pos_x[:, 0::2].sin(), pos_x[:, 1::2].cos()), dim=2).flatten(1)


def mha_official(query, pos_enc, pos_indexes, in_w, in_b, out_w, out_b, nhead):
    """Self-attention of module/attention.py MultiheadAttentionRelative (sttr-light); query [W, B, C]."""
    w, bsz, c = query.shape
    hd = c // nhead
    q, k, v = F.linear(query, in_w, in_b).chunk(3, dim=-1)
    pe = torch.index_select(pos_enc, 0, pos_indexes).view(w, w, -1)
    q_r, k_r = F.linear(pe, in_w[: 2 * c], in_b[: 2 * c]).chunk(2, dim=-1)
    scaling = float(hd) ** -0.5
    q = (q * scaling).contiguous().view(w, bsz, nhead, hd)
    q_r = (q_r * scaling).contiguous().view(w, w, nhead, hd)
    k = k.contiguous().view(w, bsz, nhead, hd)
    v = v.contiguous().view(w, bsz, nhead, hd)
    k_r = k_r.contiguous().view(w, w, nhead, hd)
    attn = torch.einsum("wnec,vnec->newv", q, k)
    attn = attn + torch.einsum("wnec,wvec->newv", q, k_r) + torch.einsum("vnec,wvec->newv", k, q_r)
    attn = F.softmax(attn, dim=-1)
    v_o = torch.bmm(attn.view(bsz * nhead, w, w), v.permute(1, 2, 0, 3).reshape(bsz * nhead, w, hd))
    v_o = v_o.reshape(bsz, nhead, w, hd).permute(2, 0, 1, 3).reshape(w, bsz, c)
    return F.linear(v_o, out_w, out_b)


def attention_case(bsz, w, c, backward, heads=4):
    def make():
        x = torch.randn(w, bsz, c, requires_grad=backward)
        p = [(torch.randn(*s) * 0.1).requires_grad_(backward) for s in ((3 * c, c), (3 * c,), (c, c), (c,))]
        pos = pos_enc_official(w, c)
        idx = (torch.linspace(w - 1, 0, w).view(w, 1) + torch.linspace(0, w - 1, w).view(1, w)).view(-1).long()
        g = torch.randn(w, bsz, c) * 1e-3
        if not backward:
            def fwd():
                with torch.no_grad():
                    mha_official(x, pos, idx, *p, heads)
            return fwd

        def step():
            for t in [x] + p:
                t.grad = None
            mha_official(x, pos, idx, *p, heads).backward(g)
        return step
    what = "fwd+bwd" if backward else "fwd"
    name = f"BM_Attention/B:{bsz}/W:{w}/C:{c}/bwd:{int(backward)}/real_time"
    return Case("attention", f"rel. attention B={bsz} W={w} C={c} {what}", name, make)


# --- optimal transport (RegressionHead._optimal_transport, 10 iterations) ----------------------------------------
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
    return (sim + u.unsqueeze(3) + v.unsqueeze(2) + torch.log(torch.tensor([2.0 * w]))).exp()


def sinkhorn_case(h, w, backward):
    def make():
        a = (torch.randn(1, h, w, w) * 3).requires_grad_(backward)
        phi = torch.tensor(0.0, requires_grad=backward)
        g = torch.full((1, h, w + 1, w + 1), 1e-3)
        if not backward:
            def fwd():
                with torch.no_grad():
                    optimal_transport_official(a, phi, 10)
            return fwd

        def step():
            a.grad = phi.grad = None
            optimal_transport_official(a, phi, 10).backward(g)
        return step
    what = "fwd+bwd" if backward else "fwd"
    return Case("sinkhorn", f"optimal transport {h}x{w}x{w} {what}", f"BM_Sinkhorn/H:{h}/W:{w}/bwd:{int(backward)}/real_time",
                make)


def sttr_cases():
    """Whole STTR-light steps (train: forward, losses, backward, AdamW; infer) at 128x256 and 256x512.

    To be filled in when a PyTorch reference model is in the repository: return Case("sttr", ...) entries whose
    `make` builds the model with random weights and a synthetic pair and returns a step callable, and whose
    `ours` names the matching endodepth_bench benchmark (e.g. BM_SttrTrainStep/256/512/real_time).
    """
    return []


def all_cases():
    return ([gemm_case(1024)] +
            [conv_case(2, 64, 128, 256, 64, False), conv_case(2, 64, 128, 256, 64, True),
             conv_case(2, 16, 128, 256, 16, True), conv_case(2, 64, 64, 128, 64, True)] +
            [attention_case(128, 128, 128, False), attention_case(128, 128, 128, True)] +
            [sinkhorn_case(64, 128, False), sinkhorn_case(64, 128, True)] + sttr_cases())


def run_ours(bench, cases, repeat):
    names = sorted({c.ours.split("/real_time")[0] for c in cases})
    filt = "^(" + "|".join(n + "/" for n in names) + ")"
    cmd = [bench, f"--benchmark_filter={filt}", "--benchmark_format=json", f"--benchmark_repetitions={repeat}",
           "--benchmark_report_aggregates_only=true"]
    print("running:", " ".join(cmd), file=sys.stderr)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def ours_medians(data):
    """Benchmark run name -> median real time in seconds (aggregate 'median' when repeated, else the single run)."""
    res = {}
    for b in data["benchmarks"]:
        name = b.get("run_name", b["name"])
        scale = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}[b.get("time_unit", "ns")]
        if b.get("run_type") == "aggregate" and b.get("aggregate_name") != "median":
            continue
        res[name] = b["real_time"] * scale
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", default="build/bin/endodepth_bench", help="endodepth_bench binary")
    ap.add_argument("--ours-json", help="a saved endodepth_bench --benchmark_format=json output (skips running it)")
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (the device's cores)")
    ap.add_argument("--repeat", type=int, default=5, help="timed repetitions (medians)")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--only", default="", help="comma-separated groups: gemm,conv,attention,sinkhorn,sttr")
    ap.add_argument("--json-out", help="also write the table as JSON here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cases = all_cases()
    if args.only:
        keep = set(args.only.split(","))
        cases = [c for c in cases if c.key in keep]
    if args.ours_json:
        with open(args.ours_json) as f:
            ours = ours_medians(json.load(f))
    else:
        ours = ours_medians(run_ours(args.bench, cases, args.repeat))
    rows = []
    for c in cases:
        t_pt, t_pt_min = timeit(c.make(), args.warmup, args.repeat)
        t_ours = ours.get(c.ours)
        rows.append({"case": c.title, "pytorch_s": t_pt, "pytorch_min_s": t_pt_min, "ours_s": t_ours,
                     "ratio_pytorch_over_ours": (t_pt / t_ours) if t_ours else None,
                     "pytorch_gflops": (c.flops / t_pt / 1e9) if c.flops else None,
                     "ours_gflops": (c.flops / t_ours / 1e9) if (c.flops and t_ours) else None})
    print(f"torch {torch.__version__}, {args.threads} threads; medians of {args.repeat}; ratio = PyTorch / ours "
          "(> 1: ours faster)")
    print(f"{'case':52s} {'PyTorch ms':>11s} {'ours ms':>9s} {'ratio':>6s} {'PT GF/s':>8s} {'our GF/s':>8s}")
    for r in rows:
        fmt = lambda v, s="{:.1f}": s.format(v) if v is not None else "-"  # noqa: E731
        print(f"{r['case']:52s} {fmt(r['pytorch_s'] and r['pytorch_s'] * 1e3):>11s} "
              f"{fmt(r['ours_s'] and r['ours_s'] * 1e3):>9s} {fmt(r['ratio_pytorch_over_ours'], '{:.2f}'):>6s} "
              f"{fmt(r['pytorch_gflops']):>8s} {fmt(r['ours_gflops']):>8s}")
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump({"torch": torch.__version__, "threads": args.threads, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
