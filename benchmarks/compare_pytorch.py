#!/usr/bin/env python3
"""Times the layers of STTR-light in PyTorch CPU next to endodepth_bench, same shapes and threads, and prints ratios.

    /usr/bin/python3 benchmarks/compare_pytorch.py                      # runs build/bin/endodepth_bench itself
    /usr/bin/python3 benchmarks/compare_pytorch.py --bench build-perf/bin/endodepth_bench --threads 2
    /usr/bin/python3 benchmarks/compare_pytorch.py --ours-json ours.json  # a saved --benchmark_format=json run
    /usr/bin/python3 benchmarks/compare_pytorch.py --only conv,gemm --repeat 7
    /usr/bin/python3 benchmarks/compare_pytorch.py --only sttr --endodepth build/bin/endodepth --sttr-repeat 3

Each comparison is a `Case`: a PyTorch callable (one forward or forward + backward, run `warmup` times, then timed
`repeat` times, median reported) and the name of the endodepth_bench benchmark timing the same computation. The
ratio printed is PyTorch's median time / ours (> 1: ours is faster). The PyTorch layers are the fixtures' own
references, imported from tests/reference/torch_refs.py. Whole STTR-light training and inference steps
(`sttr_cases()`, group `sttr`) compare tests/reference/gen_sttr.py's PyTorch model, each case in its own subprocess
(its ru_maxrss is the case's peak resident memory), with `endodepth bench --what train-step|infer --size HxW`
(`--endodepth`; its JSON gives our median and peak device bytes), `--sttr-repeat` timed steps after one warm-up each.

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

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "reference"))
from torch_refs import mha_official, op_loss, optimal_transport_official, pos_enc_official, pos_indexes  # noqa: E402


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
# (mha_official also returns the raw logits summed over the heads, as the official module computes them)
def attention_case(bsz, w, c, backward, heads=4):
    def make():
        x = torch.randn(w, bsz, c, requires_grad=backward)
        p = [(torch.randn(*s) * 0.1).requires_grad_(backward) for s in ((3 * c, c), (3 * c,), (c, c), (c,))]
        pos = pos_enc_official(w, c)
        idx = pos_indexes(w)
        g = torch.randn(w, bsz, c) * 1e-3
        if not backward:
            def fwd():
                with torch.no_grad():
                    mha_official(x, x, x, pos, idx, None, *p, heads)
            return fwd

        def step():
            for t in [x] + p:
                t.grad = None
            mha_official(x, x, x, pos, idx, None, *p, heads)[0].backward(g)
        return step
    what = "fwd+bwd" if backward else "fwd"
    name = f"BM_Attention/B:{bsz}/W:{w}/C:{c}/bwd:{int(backward)}/real_time"
    return Case("attention", f"rel. attention B={bsz} W={w} C={c} {what}", name, make)


# --- optimal transport (RegressionHead._optimal_transport, 10 iterations) ----------------------------------------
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


# --- whole STTR-light steps ----------------------------------------------------------------------------------------
# PyTorch: tests/reference/gen_sttr.py (our re-statement of the official sttr-light model, official W x W relative
# attention) with its seeded official-style weights and its procedural pair at the requested size; ours: `endodepth
# bench --what train-step|infer --size HxW` (cli/cmd_bench.cpp: random weights, a data/synth.h pair). A train step is
# the same in both: zero_grad, training-mode forward with the GT occlusion, the four STTR losses + 0.05 x OP loss (on
# depth fx B / max(disp, 0.01) against GT depth), backward, clip_grad_norm_(0.1), AdamW (lr 1e-5, wd 1e-4); an
# inference step is an eval-mode forward under no_grad plus reading the disparity. Each PyTorch case runs in its own
# subprocess (this script with --sttr-worker) so that its ru_maxrss is the peak of that case alone.
STTR_OP_WEIGHT = 0.05
STTR_SIZES = [(128, 256), (256, 512)]  # --sttr-sizes


def rss_bytes():
    """Current resident set size of this process (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return -1


def sttr_worker(what, h, w, repeat, warmup, threads):
    """Runs in a subprocess: builds the PyTorch model and one pair, times `repeat` steps after `warmup`, prints JSON."""
    import resource
    import numpy as np
    torch.set_num_threads(threads)
    import gen_sttr as R  # tests/reference (on sys.path above)
    train = what == "train-step"
    P = {k: torch.tensor(v, dtype=torch.float32, requires_grad=train) for k, v in R.sttr_init(1).items()}
    l8, r8, gt, occ, occ_r = R.procedural_pair(h, w, seed=3)
    left, right = R.normalize(l8), R.normalize(r8)
    fx = 1035.03 * w / 1280.0
    baseline = 4.143459
    K = (fx, fx, (w - 1) / 2.0, (h - 1) / 2.0)
    gt_t = torch.from_numpy(gt)[None]
    gt_depth = torch.where(gt_t > 0, fx * baseline / gt_t.clamp_min(1e-6), torch.zeros_like(gt_t))
    occ_t, occ_r_t = torch.from_numpy(occ)[None], torch.from_numpy(occ_r)[None]
    params = list(P.values())
    if train:
        opt = torch.optim.AdamW(params, lr=1e-5, weight_decay=1e-4)

        def step():
            opt.zero_grad(set_to_none=True)
            out = R.sttr(P, left, right, occ_t)
            total = R.losses(out, gt_t, occ_t, occ_r_t)["aggregated"]
            depth = fx * baseline / out["disp"].clamp_min(1e-2)
            total = total + STTR_OP_WEIGHT * op_loss(depth, gt_depth, K)["op"]
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, 0.1)
            opt.step()
            return float(total)
    else:
        def step():
            with torch.no_grad():
                out = R.sttr(P, left, right, None)
            return float(np.asarray(out["disp"].numpy()).mean())
    rss_setup = rss_bytes()
    t0 = time.perf_counter()
    for _ in range(warmup):
        value = step()
    warm_s = time.perf_counter() - t0
    ts, cpu = [], []
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        value = step()
        ts.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"what": what, "size": f"{h}x{w}", "repeat": repeat, "threads": torch.get_num_threads(),
                      "times_s": ts, "median_s": statistics.median(ts), "min_s": min(ts), "warmup_s": warm_s,
                      "cpu_times_s": cpu, "median_cpu_s": statistics.median(cpu),
                      "peak_rss_bytes": peak, "rss_after_setup_bytes": rss_setup, "value": value}))


class SttrCase(Case):
    """A whole step: PyTorch in a subprocess (sttr_worker), ours from `endodepth bench` (or BM_Sttr* in --ours-json)."""

    def __init__(self, what, h, w):
        bm = "BM_SttrTrainStep" if what == "train-step" else "BM_SttrInfer"
        iters = 3 if h * w <= 128 * 256 else 1  # bench_sttr.cpp's fixed iteration counts
        super().__init__("sttr", f"STTR-light {what} {h}x{w}", f"{bm}/H:{h}/W:{w}/iterations:{iters}/real_time", None)
        self.what, self.h, self.w = what, h, w

    def run_pytorch(self, args):
        cmd = [sys.executable, os.path.abspath(__file__), "--sttr-worker", self.what, f"{self.h}x{self.w}",
               "--repeat", str(args.sttr_repeat), "--warmup", str(args.warmup), "--threads", str(args.threads)]
        print("running:", " ".join(cmd), file=sys.stderr)
        return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])

    def run_ours(self, args):
        cmd = [args.endodepth, "bench", "--what", self.what, "--size", f"{self.h}x{self.w}", "--repeat",
               str(args.sttr_repeat)]
        print("running:", " ".join(cmd), file=sys.stderr)
        return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])


def sttr_cases():
    """Whole STTR-light steps (train: forward, losses, backward, clip, AdamW; infer) at 128x256 and 256x512."""
    return [SttrCase(what, h, w) for h, w in STTR_SIZES for what in ("train-step", "infer")]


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
    ap.add_argument("--endodepth", default="build/bin/endodepth", help="endodepth binary (whole STTR-light steps)")
    ap.add_argument("--sttr-repeat", type=int, default=3, help="timed whole STTR-light steps per case (medians)")
    ap.add_argument("--sttr-worker", nargs=2, metavar=("WHAT", "HxW"), help=argparse.SUPPRESS)
    ap.add_argument("--sttr-sizes", default="128x256,256x512", help="whole-step sizes HxW, comma-separated")
    args = ap.parse_args()
    STTR_SIZES[:] = [tuple(int(v) for v in s.split("x")) for s in args.sttr_sizes.split(",") if s]
    if args.sttr_worker:
        what, size = args.sttr_worker
        h, w = (int(v) for v in size.split("x"))
        sttr_worker(what, h, w, args.repeat, args.warmup, args.threads)
        return 0
    torch.set_num_threads(args.threads)
    cases = all_cases()
    if args.only:
        keep = set(args.only.split(","))
        cases = [c for c in cases if c.key in keep]
    layer_cases = [c for c in cases if not isinstance(c, SttrCase)]
    if args.ours_json:
        with open(args.ours_json) as f:
            ours = ours_medians(json.load(f))
    elif layer_cases:
        ours = ours_medians(run_ours(args.bench, layer_cases, args.repeat))
    else:
        ours = {}
    rows, mem_rows = [], []
    for c in cases:
        if isinstance(c, SttrCase):
            # Ours first (the CLI, unless a saved endodepth_bench JSON has the BM_Sttr* entry), then PyTorch.
            o = None if c.ours in ours else c.run_ours(args)
            t_ours = ours[c.ours] if o is None else o["median_s"]
            pt = c.run_pytorch(args)
            t_pt, t_pt_min = pt["median_s"], pt["min_s"]
            mem_rows.append({"case": c.title, "pytorch_peak_rss_bytes": pt["peak_rss_bytes"],
                             "pytorch_rss_after_setup_bytes": pt["rss_after_setup_bytes"],
                             "ours_peak_device_bytes": o["peak_device_bytes"] if o else None,
                             "ours_device_bytes_persistent": o["device_bytes_persistent"] if o else None,
                             "ours_host_peak_rss_bytes": o["host_peak_rss_bytes"] if o else None,
                             "ours_times_s": o["times_s"] if o else None, "pytorch_times_s": pt["times_s"],
                             "ours_median_cpu_s": o.get("median_cpu_s") if o else None,
                             "pytorch_median_cpu_s": pt["median_cpu_s"]})
        else:
            t_pt, t_pt_min = timeit(c.make(), args.warmup, args.repeat)
            t_ours = ours.get(c.ours)
        rows.append({"case": c.title, "pytorch_s": t_pt, "pytorch_min_s": t_pt_min, "ours_s": t_ours,
                     "ratio_pytorch_over_ours": (t_pt / t_ours) if t_ours else None,
                     "pytorch_gflops": (c.flops / t_pt / 1e9) if c.flops else None,
                     "ours_gflops": (c.flops / t_ours / 1e9) if (c.flops and t_ours) else None})
    print(f"torch {torch.__version__}, {args.threads} threads; medians of {args.repeat} (whole STTR steps: "
          f"{args.sttr_repeat}); ratio = PyTorch / ours (> 1: ours faster)")
    print(f"{'case':52s} {'PyTorch ms':>11s} {'ours ms':>9s} {'ratio':>6s} {'PT GF/s':>8s} {'our GF/s':>8s}")
    for r in rows:
        fmt = lambda v, s="{:.1f}": s.format(v) if v is not None else "-"  # noqa: E731
        print(f"{r['case']:52s} {fmt(r['pytorch_s'] and r['pytorch_s'] * 1e3):>11s} "
              f"{fmt(r['ours_s'] and r['ours_s'] * 1e3):>9s} {fmt(r['ratio_pytorch_over_ours'], '{:.2f}'):>6s} "
              f"{fmt(r['pytorch_gflops']):>8s} {fmt(r['ours_gflops']):>8s}")
    if mem_rows:
        mb = lambda v: f"{v / 1e6:.0f}" if v is not None else "-"  # noqa: E731
        sec = lambda v: f"{v:.2f}" if v is not None else "-"  # noqa: E731
        print(f"\nwhole steps (the rows above are medians of {args.sttr_repeat} after {args.warmup} warm-up): "
              "process CPU seconds per step (all threads) and memory in MB (1e6 bytes)")
        print(f"{'case':36s} {'PT cpu s':>8s} {'our cpu s':>9s} {'PT peak RSS':>11s} {'PT RSS setup':>12s} "
              f"{'our peak dev':>12s} {'our persist':>11s} {'our peak RSS':>12s}")
        for r in mem_rows:
            print(f"{r['case']:36s} {sec(r['pytorch_median_cpu_s']):>8s} {sec(r['ours_median_cpu_s']):>9s} "
                  f"{mb(r['pytorch_peak_rss_bytes']):>11s} {mb(r['pytorch_rss_after_setup_bytes']):>12s} "
                  f"{mb(r['ours_peak_device_bytes']):>12s} {mb(r['ours_device_bytes_persistent']):>11s} "
                  f"{mb(r['ours_host_peak_rss_bytes']):>12s}")
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump({"torch": torch.__version__, "threads": args.threads, "rows": rows, "memory": mem_rows}, f,
                      indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
