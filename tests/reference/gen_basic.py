#!/usr/bin/env python3
"""Reference values for the first kernels (element-wise, reductions, GEMM, AdamW, gradient clipping), from PyTorch.

Run from the repository root with a Python that has torch and numpy (Debian: apt-get install python3-torch):
    /usr/bin/python3 tests/reference/gen_basic.py
Writes tests/reference/data/basic.safetensors. Inputs are generated here and stored, so the C++ tests read inputs,
upstream gradients and expected outputs/gradients from the file. Odd sizes on purpose.
"""
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import st_io  # noqa: E402  (tools/st_io.py)

torch.manual_seed(0)
torch.set_default_dtype(torch.float32)
out = {}


def leaf(t):
    return t.clone().detach().requires_grad_(True)


def put(prefix, **kw):
    for k, v in kw.items():
        out[f"{prefix}.{k}"] = v.detach().clone().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)


# --- element-wise, shape [3, 5, 7] -----------------------------------------------------------------------------------
shape = (3, 5, 7)
a, b = torch.randn(shape), torch.randn(shape)
a[0, 0, :3] = torch.tensor([0.0, -0.0, 1e-8])  # ReLU at and near the kink
g = torch.randn(shape)
for name, fn in [("add", lambda x, y: x + y), ("mul", lambda x, y: x * y)]:
    x, y = leaf(a), leaf(b)
    z = fn(x, y)
    z.backward(g)
    put(name, a=a, b=b, g=g, out=z, grad_a=x.grad, grad_b=y.grad)
x = leaf(a)
z = x * -1.75
z.backward(g)
put("scale", x=a, s=np.float32(-1.75), g=g, out=z, grad_x=x.grad)
x = leaf(a)
z = torch.relu(x)
z.backward(g)
put("relu", x=a, g=g, out=z, grad_x=x.grad)

# --- reductions over 1037 elements -----------------------------------------------------------------------------------
r = torch.randn(1037) * 3 + 0.5
for name, fn in [("sum", torch.sum), ("mean", torch.mean)]:
    x = leaf(r)
    z = fn(x)
    z.backward(torch.tensor(0.625))
    put(name, x=r, g=np.float32(0.625), out=z, grad_x=x.grad)

# --- GEMM: every transpose combination, 2-D and batched, broadcast operand -------------------------------------------
M, K, N = 17, 23, 9
for ta in (0, 1):
    for tb in (0, 1):
        A = torch.randn((K, M) if ta else (M, K))
        B = torch.randn((N, K) if tb else (K, N))
        G = torch.randn(M, N)
        x, y = leaf(A), leaf(B)
        C = (x.t() if ta else x) @ (y.t() if tb else y)
        C.backward(G)
        put(f"gemm_t{ta}{tb}", a=A, b=B, g=G, out=C, grad_a=x.grad, grad_b=y.grad)
# batched [3, 5, 11] x shared [11, 7] (e.g. a linear layer over a batch)
A, B, G = torch.randn(3, 5, 11), torch.randn(11, 7), torch.randn(3, 5, 7)
x, y = leaf(A), leaf(B)
C = x @ y
C.backward(G)
put("bgemm_shared_b", a=A, b=B, g=G, out=C, grad_a=x.grad, grad_b=y.grad)
# batched with both transposed: [2, 13, 6]^T x [2, 4, 13]^T -> [2, 6, 4]
A, B, G = torch.randn(2, 13, 6), torch.randn(2, 4, 13), torch.randn(2, 6, 4)
x, y = leaf(A), leaf(B)
C = x.transpose(1, 2) @ y.transpose(1, 2)
C.backward(G)
put("bgemm_t11", a=A, b=B, g=G, out=C, grad_a=x.grad, grad_b=y.grad)

# --- AdamW: 6 steps on two parameters with given gradients; weight decay 0.1, lr 1e-2 --------------------------------
p0, p1 = torch.randn(37), torch.randn(5, 3)
grads = [(torch.randn(37), torch.randn(5, 3)) for _ in range(6)]
w0, w1 = leaf(p0), leaf(p1)
opt = torch.optim.AdamW([w0, w1], lr=1e-2, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.1)
put("adamw", p0=p0, p1=p1)
for s, (g0, g1) in enumerate(grads):
    opt.zero_grad()
    w0.grad, w1.grad = g0.clone(), g1.clone()
    opt.step()
    put(f"adamw.step{s}", g0=g0, g1=g1, p0=w0, p1=w1)

# --- gradient-norm clipping then AdamW (STTR's recipe: clip 0.1, wd 1e-4) ---------------------------------------------
w0, w1 = leaf(p0), leaf(p1)
opt = torch.optim.AdamW([w0, w1], lr=1e-3, weight_decay=1e-4)
for s, (g0, g1) in enumerate(grads[:3]):
    opt.zero_grad()
    w0.grad, w1.grad = g0.clone() * 0.3, g1.clone() * 0.3
    norm = torch.nn.utils.clip_grad_norm_([w0, w1], 0.1)
    opt.step()
    put(f"clip.step{s}", g0=g0 * 0.3, g1=g1 * 0.3, norm=norm, p0=w0, p1=w1)

dst = os.path.join(os.path.dirname(__file__), "data", "basic.safetensors")
os.makedirs(os.path.dirname(dst), exist_ok=True)
st_io.save(dst, out, {"generator": "tests/reference/gen_basic.py", "torch": torch.__version__}, atleast_1d=True)
print(f"wrote {dst}: {len(out)} tensors")
