#!/usr/bin/env python3
"""Converts an official STTR-light checkpoint (mli0603/stereo-transformer, branch sttr-light: a .pth.tar whose
state_dict is under the key "state_dict") to a safetensors weight file that `endodepth infer/grad` load, and back.

    /usr/bin/python3 tools/convert_sttr_checkpoint.py sttr_light_sceneflow_pretrained_model.pth.tar W.safetensors
    /usr/bin/python3 tools/convert_sttr_checkpoint.py --to-pth W.safetensors W.pth.tar   # for the official code

Floating tensors are written as F32 under their official names (a "module." prefix left by DataParallel is
removed); the BatchNorm `num_batches_tracked` buffers are kept as I64 (endodepth ignores exactly those). The reverse
direction writes {"state_dict": ...} with the same names, which the official model loads with strict=True (our
weight files carry the num_batches_tracked buffers for that reason). Needs torch and numpy only (the safetensors
reader and writer is tools/st_io.py, next to this file).
"""
import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import st_io  # noqa: E402  (tools/st_io.py, the safetensors reader and writer)

EXPECTED_PARAMETERS = 2333347


def to_safetensors(src, dst):
    ckpt = torch.load(src, map_location="cpu")
    if isinstance(ckpt, dict) and "state_dict" in ckpt:
        sd = ckpt["state_dict"]
    else:
        sys.exit("%s: no 'state_dict' key (keys: %s)" % (src, ", ".join(map(str, list(ckpt)[:10]))))
    tensors, params = {}, 0
    for name, t in sd.items():
        if name.startswith("module."):
            name = name[len("module."):]
        if not torch.is_tensor(t):
            sys.exit("%s: entry %s is not a tensor" % (src, name))
        if t.is_floating_point():
            tensors[name] = t.detach().cpu().float().numpy()
            params += t.numel()
        elif name.endswith("num_batches_tracked"):
            tensors[name] = t.detach().cpu().long().numpy()
        else:
            sys.exit("%s: tensor %s has dtype %s (expected floating point)" % (src, name, t.dtype))
    if params != EXPECTED_PARAMETERS:
        print("warning: %d parameters, STTR-light has %d" % (params, EXPECTED_PARAMETERS), file=sys.stderr)
    st_io.save(dst, tensors, {"format": "pt", "model": "sttr-light", "source": os.path.basename(src)})
    print("%s: %d tensors, %d parameters" % (dst, len(tensors), params))


def to_pth(src, dst):
    sd = {k: torch.from_numpy(np.array(v)) for k, v in st_io.load(src).items()}
    tmp = "%s.tmp.%d" % (dst, os.getpid())
    torch.save({"state_dict": sd}, tmp)
    os.replace(tmp, dst)
    print("%s: %d tensors" % (dst, len(sd)))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument("--to-pth", action="store_true", help="safetensors -> .pth.tar ({'state_dict': ...})")
    a = ap.parse_args()
    (to_pth if a.to_pth else to_safetensors)(a.src, a.dst)


if __name__ == "__main__":
    main()
