#!/usr/bin/env python3
"""Reference values for the CNN kernels (conv2d, conv-transpose2d + centre crop, weight norm, BatchNorm2d with
batch statistics, LeakyReLU / sigmoid / tanh, avg-pool, bilinear / nearest resizing, concat / narrow / crop), from
PyTorch.

Run from the repository root with a Python that has torch and numpy (Debian: apt-get install python3-torch):
    /usr/bin/python3 tests/reference/gen_cnn.py
Writes tests/reference/data/cnn.safetensors. Inputs are drawn in fp32 and stored; the expected outputs and
gradients are computed by PyTorch in float64 from those fp32 values (then stored as fp32), so the C++ tests compare
against a double-precision reference. Shapes are odd on purpose (batch 2, non-square, strides, borders).
"""
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import st_io  # noqa: E402  (tools/st_io.py)

torch.manual_seed(0)
out = {}


def f32(*shape, scale=1.0):
    return (torch.randn(*shape) * scale).float()


def run(prefix, fn, inputs, grad_inputs=None):
    """Stores inputs, a random upstream gradient g, out = fn(*inputs) and d<sum(g * out)>/d input for every
    input named in grad_inputs (all by default), computed in float64."""
    names = list(inputs)
    xs = {k: v.double().clone().requires_grad_(grad_inputs is None or k in grad_inputs) for k, v in inputs.items()}
    y = fn(**xs)
    g = torch.randn(y.shape).float()
    y.backward(g.double())
    for k in names:
        out[f"{prefix}.{k}"] = inputs[k].numpy()
        if xs[k].grad is not None:
            out[f"{prefix}.grad_{k}"] = xs[k].grad.float().numpy()
    out[f"{prefix}.g"] = g.numpy()
    out[f"{prefix}.out"] = y.detach().float().numpy()


def conv_fixtures(cases):
    """One fixture per case (name, N, Cin, H, W, Cout, k, stride, pad, bias), drawn in order."""
    for name, N, Cin, H, W, Cout, k, s, p, bias in cases:
        inputs = {"x": f32(N, Cin, H, W), "w": f32(Cout, Cin, k, k, scale=0.3)}
        if bias:
            inputs["b"] = f32(Cout)
        run(name, lambda x, w, b=None, s=s, p=p: F.conv2d(x, w, b, stride=s, padding=p), inputs)
        out[f"{name}.geom"] = np.array([s, p], dtype=np.int64)


# --- conv2d ----------------------------------------------------------------------------------------------------------
conv_cases = [  # name, N, Cin, H, W, Cout, k, stride, pad, bias
    ("conv_k3s1p1", 2, 3, 9, 11, 5, 3, 1, 1, True),
    ("conv_k3s2p1", 2, 4, 13, 10, 6, 3, 2, 1, False),
    ("conv_k4s2p1", 2, 3, 14, 11, 5, 4, 2, 1, True),  # U-Net down-step
    ("conv_k1s2p0", 2, 5, 9, 12, 7, 1, 2, 0, False),  # BasicBlock downsample
    ("conv_k1s1p0", 2, 6, 7, 5, 3, 1, 1, 0, True),
    ("conv_k3s1p0", 1, 2, 6, 9, 3, 3, 1, 0, True),
]
conv_fixtures(conv_cases)

# --- conv-transpose2d ------------------------------------------------------------------------------------------------
# STTR tokenizer up-step: k3 s2 p0 -> 2n + 1, then centre crop to the skip's size (offset (size - target) // 2).
x = f32(2, 4, 5, 7)
w = f32(4, 3, 3, 3, scale=0.3)
b = f32(3)
run("convt_k3s2p0", lambda x, w, b: F.conv_transpose2d(x, w, b, stride=2, padding=0), {"x": x, "w": w, "b": b})


def convt_crop(x, w, b, th=10, tw=13):
    y = F.conv_transpose2d(x, w, b, stride=2, padding=0)
    oh, ow = (y.shape[2] - th) // 2, (y.shape[3] - tw) // 2
    return y[:, :, oh:oh + th, ow:ow + tw]


run("convt_k3s2p0_crop", convt_crop, {"x": x, "w": w, "b": b})
# U-Net up-step: k4 s2 p1 -> 2n.
run("convt_k4s2p1", lambda x, w, b: F.conv_transpose2d(x, w, b, stride=2, padding=1),
    {"x": f32(2, 5, 6, 5), "w": f32(5, 4, 4, 4, scale=0.3), "b": f32(4)})
run("convt_k4s2p1_nobias", lambda x, w: F.conv_transpose2d(x, w, None, stride=2, padding=1),
    {"x": f32(1, 3, 4, 7), "w": f32(3, 2, 4, 4, scale=0.3)})

# --- weight norm (torch.nn.utils.weight_norm, dim = 0) ---------------------------------------------------------------
def wn(v, gain):
    return torch._weight_norm(v, gain, 0)


# (the gain is called "gain" here: ".g" is the upstream gradient of every fixture)
run("weight_norm", wn, {"v": f32(6, 5, 3, 3), "gain": f32(6, 1, 1, 1).abs() + 0.5})

# --- BatchNorm2d with batch statistics (training mode, no running stats) --------------------------------------------
def bn(x, weight, bias):
    return F.batch_norm(x, None, None, weight, bias, training=True, momentum=0.0, eps=1e-5)


run("batchnorm", bn, {"x": f32(2, 5, 7, 9, scale=2.0) + 0.7, "weight": f32(5), "bias": f32(5)})
run("batchnorm_b1", bn, {"x": f32(1, 3, 5, 6), "weight": f32(3), "bias": f32(3)})

# --- activations -----------------------------------------------------------------------------------------------------
xa = f32(2, 3, 7, 5, scale=2.0)
xa[0, 0, 0, :3] = torch.tensor([0.0, -1e-8, 1e-8])
run("leaky_relu", lambda x: F.leaky_relu(x, 0.2), {"x": xa})
run("sigmoid", torch.sigmoid, {"x": xa * 3})
run("tanh", torch.tanh, {"x": xa})

# --- average pooling (k = stride) ------------------------------------------------------------------------------------
xp = f32(2, 2, 33, 49)
for k in (16, 8, 4, 2):
    run(f"avgpool_k{k}", lambda x, k=k: F.avg_pool2d(x, k, k), {"x": xp})
run("avgpool_k3_odd", lambda x: F.avg_pool2d(x, 3, 3), {"x": f32(2, 2, 11, 7)})

# --- resizing --------------------------------------------------------------------------------------------------------
resize_cases = [  # name, input shape, output size
    ("bilinear_up", (2, 3, 5, 7), (11, 16)),
    ("bilinear_down", (2, 3, 13, 17), (5, 6)),
    ("bilinear_mixed", (1, 2, 4, 9), (9, 4)),
    ("bilinear_from1", (2, 2, 1, 3), (3, 7)),  # an SPP branch pooled to a single row
    ("bilinear_same", (1, 2, 5, 6), (5, 6)),
]
for name, shape, size in resize_cases:
    run(name, lambda x, size=size: F.interpolate(x, size=size, mode="bilinear", align_corners=False),
        {"x": f32(*shape)})
    out[f"{name}.size"] = np.array(size, dtype=np.int64)
nearest_cases = [
    ("nearest_x4", (2, 2, 5, 7), (20, 28)),
    ("nearest_x2", (1, 3, 4, 3), (8, 6)),
    ("nearest_x3", (1, 2, 5, 4), (15, 12)),
    ("nearest_up", (2, 2, 5, 7), (12, 9)),
    ("nearest_down", (1, 2, 13, 17), (5, 6)),
]
for name, shape, size in nearest_cases:
    run(name, lambda x, size=size: F.interpolate(x, size=size, mode="nearest"), {"x": f32(*shape)})
    out[f"{name}.size"] = np.array(size, dtype=np.int64)

# --- concat / narrow / crop ------------------------------------------------------------------------------------------
run("concat", lambda a, b, c: torch.cat([a, b, c], 1),
    {"a": f32(2, 3, 5, 7), "b": f32(2, 1, 5, 7), "c": f32(2, 4, 5, 7)})
run("narrow", lambda x: x[:, 2:7].contiguous(), {"x": f32(2, 9, 4, 5)})
run("crop", lambda x: x[:, :, 2:8, 1:5].contiguous(), {"x": f32(2, 3, 9, 7)})

# --- composites: the ops chained as the networks use them (autograd through every op) -------------------------------
def backbone_block(x, w1, bn1w, bn1b, w2, bn2w, bn2b, w3, b3):
    # conv3x3 s2 + BN + ReLU; SPP-like branch: avg-pool 4, 1x1 conv, BN, ReLU, bilinear back, concat;
    # tokenizer up-step: conv-transpose k3 s2 p0 (2n+1), centre crop, sigmoid
    y1 = F.relu(bn(F.conv2d(x, w1, None, stride=2, padding=1), bn1w, bn1b))
    br = F.relu(bn(F.conv2d(F.avg_pool2d(y1, 4, 4), w2), bn2w, bn2b))
    up = F.interpolate(br, size=y1.shape[2:], mode="bilinear", align_corners=False)
    cat = torch.cat([y1, up], 1)
    t = F.conv_transpose2d(cat, w3, b3, stride=2, padding=0)
    th, tw = 2 * y1.shape[2], 2 * y1.shape[3]
    oh, ow = (t.shape[2] - th) // 2, (t.shape[3] - tw) // 2
    return torch.sigmoid(t[:, :, oh:oh + th, ow:ow + tw])


run("block_backbone", backbone_block,
    {"x": f32(2, 3, 25, 35), "w1": f32(8, 3, 3, 3, scale=0.3), "bn1w": f32(8), "bn1b": f32(8),
     "w2": f32(4, 8, 1, 1, scale=0.3), "bn2w": f32(4), "bn2b": f32(4), "w3": f32(12, 5, 3, 3, scale=0.3),
     "b3": f32(5)})


def unet_block(x, w1, bnw, bnb, w2, b2, v, gain, b3):
    # U-Net down/up step (k4 s2 p1, LeakyReLU 0.2, BN, tanh), then a weight-normalised 3x3 conv (CAL). (No bias
    # before the BN: its gradient is exactly 0 there.)
    d = F.leaky_relu(bn(F.conv2d(x, w1, None, stride=2, padding=1), bnw, bnb), 0.2)
    u = torch.tanh(F.conv_transpose2d(d, w2, b2, stride=2, padding=1))
    return F.relu(F.conv2d(torch.cat([u, x], 1), torch._weight_norm(v, gain, 0), b3, padding=1))


run("block_unet", unet_block,
    {"x": f32(2, 3, 14, 22), "w1": f32(6, 3, 4, 4, scale=0.3), "bnw": f32(6), "bnb": f32(6),
     "w2": f32(6, 4, 4, 4, scale=0.3), "b2": f32(4), "v": f32(5, 7, 3, 3), "gain": f32(5, 1, 1, 1).abs() + 0.5,
     "b3": f32(5)})

# --- conv2d, direct stride-1 path (kernels/conv_direct.cl) ------------------------------------------------------------
# Shapes at the edges of its register tiles (8 output channels x 32 pixels, 4-row weight-gradient blocks): channel
# counts not multiples of 8, widths just past a tile, odd heights, batch 1 and 3, padding 0 / 2. Drawn from their
# own seed, after everything above, so the earlier fixtures keep their values.
torch.manual_seed(1)
direct_cases = [  # name, N, Cin, H, W, Cout, k, stride, pad, bias
    ("conv_direct_odd", 3, 9, 7, 37, 10, 3, 1, 1, True),
    ("conv_direct_n1", 1, 8, 6, 33, 17, 3, 1, 1, False),
    ("conv_direct_p2", 2, 3, 5, 19, 4, 3, 1, 2, True),
    ("conv_direct_p0", 3, 5, 9, 70, 3, 3, 1, 0, True),
]
conv_fixtures(direct_cases)

dst = os.path.join(os.path.dirname(__file__), "data", "cnn.safetensors")
os.makedirs(os.path.dirname(dst), exist_ok=True)
st_io.save(dst, out, {"generator": "tests/reference/gen_cnn.py", "torch": torch.__version__}, atleast_1d=True)
print(f"wrote {dst}: {len(out)} tensors, {os.path.getsize(dst)} bytes")
