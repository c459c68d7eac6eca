#!/usr/bin/env python3
"""Reference values for the specularity losses (loss/bce.h): binary cross-entropy on probabilities with and
without a per-element weight (F.binary_cross_entropy, reduction 'none' and 'mean'), and the L1 distance
(torch.abs(a - b), F.l1_loss), from PyTorch.

Run from the repository root with a Python that has torch and numpy (Debian: apt-get install python3-torch):
    /usr/bin/python3 tests/reference/gen_specular.py
Writes tests/reference/data/specular.safetensors (a few KB). Inputs are drawn in fp32 and stored; outputs and
gradients are computed in float64 from those values. Probabilities include exact 0 and 1 (logs clamped at -100).
"""
import os
import sys

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import st_io  # noqa: E402  (tools/st_io.py)

torch.manual_seed(6)
out = {}


def run(prefix, fn, inputs, grad_inputs):
    xs = {k: v.double().clone().requires_grad_(k in grad_inputs) for k, v in inputs.items()}
    y = fn(**xs)
    g = torch.randn(y.shape).float()
    y.backward(g.double())
    for k, v in inputs.items():
        out[f"{prefix}.{k}"] = v.numpy()
        if xs[k].grad is not None:
            out[f"{prefix}.grad_{k}"] = xs[k].grad.float().numpy()
    out[f"{prefix}.g"] = g.numpy()
    out[f"{prefix}.out"] = y.detach().float().numpy()


shape = (2, 1, 7, 9)
p = torch.rand(shape).float() * 0.98 + 0.01
t = (torch.rand(shape) > 0.7).float()
t[0, 0, 0, :3] = torch.tensor([0.25, 0.5, 0.9])  # soft targets too
w = (1 + 3 * t).float()
run("bce", lambda p, t: F.binary_cross_entropy(p, t, reduction="none"), {"p": p, "t": t}, ["p"])
run("bce_weighted", lambda p, t, w: F.binary_cross_entropy(p, t, weight=w, reduction="none"),
    {"p": p, "t": t, "w": w}, ["p"])
run("bce_mean", lambda p, t, w: F.binary_cross_entropy(p, t, weight=w), {"p": p, "t": t, "w": w}, ["p"])
# Saturated probabilities: exact 0 and 1 against both targets (finite, logs clamped at -100). The gradient at the
# exact ends is PyTorch's (p - t) / max(p (1 - p), 1e-12) without a clamp; stored forward only.
ps = torch.tensor([0.0, 0.0, 1.0, 1.0, 1e-8, 1 - 1e-7]).float()
ts = torch.tensor([0.0, 1.0, 0.0, 1.0, 1.0, 0.0]).float()
out["bce_saturated.p"] = ps.numpy()
out["bce_saturated.t"] = ts.numpy()
out["bce_saturated.out"] = F.binary_cross_entropy(ps.double(), ts.double(), reduction="none").float().numpy()

a = torch.randn(2, 3, 5, 6).float()
b = torch.randn(2, 3, 5, 6).float()
b[0, 0, 0, 0] = a[0, 0, 0, 0]  # a tie: gradient 0
run("abs_diff", lambda a, b: torch.abs(a - b), {"a": a, "b": b}, ["a", "b"])
run("l1", lambda a, b: F.l1_loss(a, b), {"a": a, "b": b}, ["a", "b"])

path = os.path.join(os.path.dirname(__file__), "data", "specular.safetensors")
st_io.save(path, out, {"generator": "gen_specular.py", "torch": torch.__version__}, atleast_1d=True)
print("wrote", path, len(out), "tensors")
