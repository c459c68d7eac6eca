#!/usr/bin/env python3
"""Reference values for the layout ops (permute, gather along the last axis), from PyTorch.

    /usr/bin/python3 tests/reference/gen_layout.py   ->   tests/reference/data/layout.safetensors
"""
import os
import sys

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import st_io  # noqa: E402  (tools/st_io.py)

torch.manual_seed(3)
out = {}
x = torch.randn(2, 3, 5, 7)
g = torch.randn(2, 5, 7, 3)
xl = x.clone().requires_grad_(True)
y = xl.permute(0, 2, 3, 1).contiguous()
y.backward(g)
out.update({"permute.x": x, "permute.g": g, "permute.out": y.detach(), "permute.grad_x": xl.grad})

x = torch.randn(3, 4, 11)
idx = torch.randint(0, 11, (3, 4, 6))
idx[0, 0, :] = 5  # repeated indices: gradients add up
g = torch.randn(3, 4, 6)
xl = x.clone().requires_grad_(True)
y = torch.gather(xl, -1, idx)
y.backward(g)
out.update({"gather.x": x, "gather.index": idx.float(), "gather.g": g, "gather.out": y.detach(),
            "gather.grad_x": xl.grad})

dst = os.path.join(os.path.dirname(__file__), "data", "layout.safetensors")
st_io.save(dst, {k: v.detach().numpy() for k, v in out.items()},
           {"generator": "tests/reference/gen_layout.py", "torch": torch.__version__}, atleast_1d=True)
print(f"wrote {dst}: {len(out)} tensors")
