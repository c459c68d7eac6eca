"""Minimal safetensors reader and writer on numpy: the one copy used by tools/convert_sttr_checkpoint.py and by the
PyTorch fixture scripts (tests/reference/gen_*.py), so neither needs the `safetensors` package (Debian 12 has no
python3-safetensors) — numpy only.

It lives in tools/ because the converter is a standalone tool run from a checkout; the fixture scripts add tools/ to
sys.path relative to their own file.

Format: 8-byte little-endian header length, a JSON header {"__metadata__": {str: str}, name: {dtype, shape,
data_offsets}} padded with spaces to a multiple of 8 bytes, then the raw little-endian data in name order.
"""
import json
import os
import struct

import numpy as np

_DTYPES = {np.dtype("float32"): "F32", np.dtype("float64"): "F64", np.dtype("int64"): "I64",
           np.dtype("int32"): "I32", np.dtype("uint8"): "U8"}
_NP = {v: k for k, v in _DTYPES.items()}


def save(path, tensors, metadata=None, atleast_1d=False):
    """Writes {name: array-like} to path (atomically: a temporary file, then a rename). Dtypes other than F32, F64,
    I64, I32 and U8 (bool, float16, ...) are stored as F32. 0-d arrays keep their shape [] unless atleast_1d, which
    stores them as [1] (the committed fixtures in tests/reference/data store their scalars so)."""
    header, blobs, off = {}, [], 0
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    for name in sorted(tensors):
        a = np.array(tensors[name], order="C")
        if atleast_1d:
            a = np.atleast_1d(a)
        if a.dtype not in _DTYPES:
            a = a.astype(np.float32)
        b = a.astype(a.dtype.newbyteorder("<")).tobytes()
        header[name] = {"dtype": _DTYPES[a.dtype], "shape": list(a.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    h += b" " * ((8 - (8 + len(h)) % 8) % 8)
    tmp = "%s.tmp.%d" % (path, os.getpid())
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)


def load(path):
    """Reads path -> {name: read-only numpy array} (the metadata is skipped)."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    out = {}
    for name, v in header.items():
        if name == "__metadata__":
            continue
        b, e = v["data_offsets"]
        out[name] = np.frombuffer(data[b:e], dtype=_NP[v["dtype"]].newbyteorder("<")).reshape(v["shape"])
    return out
