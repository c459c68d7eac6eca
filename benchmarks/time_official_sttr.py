#!/usr/bin/env python3
"""Times the official PyTorch STTR-light on CPU, for the side-by-side in docs/performance.md.

The official code is not part of endodepth: clone it yourself and point --official at it, e.g.

    git clone -b sttr-light https://github.com/mli0603/stereo-transformer /tmp/sttr-light
    /usr/bin/python3 benchmarks/time_official_sttr.py --official /tmp/sttr-light --what train --size 256x512

(needs torch and torchvision; Debian: python3-torch python3-torchvision, and libopenblas0-pthread so that torch's
matrix products do not fall back to the reference BLAS). A train step is what `endodepth bench --what train-step`
times without the OP loss: training-mode forward with GT disparity and (empty) occlusion masks, the official
Criterion (rr, l1_raw, l1, occ_be, weights 1), backward, clip_grad_norm_(0.1), AdamW (lr 1e-5, wd 1e-4). An infer
step is the eval-mode forward under no_grad plus reading the disparity. One warm-up step, then --repeat timed
steps; prints one JSON line with median_s, min_s and the process's peak RSS (ru_maxrss) - run one process per case.
"""
import argparse
import json
import resource
import sys
import time


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--official", required=True, help="checkout of mli0603/stereo-transformer, branch sttr-light")
    p.add_argument("--what", choices=("train", "infer"), default="train")
    p.add_argument("--size", default="256x512", help="HxW")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    h, w = (int(v) for v in a.size.lower().split("x"))
    sys.path.insert(0, a.official)
    import torch
    from module.loss import build_criterion
    from module.sttr import STTR
    from utilities.misc import NestedTensor

    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    args = argparse.Namespace(channel_dim=128, position_encoding="sine1d_rel", num_attn_layers=6, nheads=4,
                              regression_head="ot", context_adjustment_layer="cal", cal_num_blocks=8,
                              cal_feat_dim=16, cal_expansion_ratio=4, downsample=4, px_error_threshold=3,
                              validation_max_disp=-1, loss_weight="rr:1.0, l1_raw:1.0, l1:1.0, occ_be:1.0")
    model = STTR(args)
    criterion = build_criterion(args)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-5, weight_decay=1e-4)
    left, right = torch.randn(1, 3, h, w), torch.randn(1, 3, h, w)
    disp = torch.rand(1, h, w) * 30 + 1
    occ = torch.zeros(1, h, w, dtype=torch.bool)

    def step():
        if a.what == "train":
            model.train()
            x = NestedTensor(left, right, disp=disp, occ_mask=occ, occ_mask_right=occ)
            losses = criterion(x, model(x))
            opt.zero_grad()
            losses["aggregated"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1)
            opt.step()
        else:
            model.eval()
            with torch.no_grad():
                model(NestedTensor(left, right))["disp_pred"].numpy()

    step()
    times = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    times.sort()
    print(json.dumps({"what": a.what, "size": a.size, "threads": a.threads, "repeat": a.repeat,
                      "median_s": times[len(times) // 2], "min_s": times[0], "times_s": times,
                      "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))


if __name__ == "__main__":
    main()
