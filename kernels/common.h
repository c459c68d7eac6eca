// Shared helpers for every kernel file. OpenCL C 1.2, fp32 only; no float atomics, no subgroups, no fp16.
#ifndef ENDODEPTH_COMMON_H
#define ENDODEPTH_COMMON_H

// Writes a backward (or accumulating) result: beta == 0 overwrites (the destination may hold garbage, even NaN),
// beta != 0 computes beta * dst + v.
#define ACCUMULATE(dst, beta, v) ((dst) = ((beta) == 0.0f) ? (v) : fma((beta), (dst), (v)))

#endif
