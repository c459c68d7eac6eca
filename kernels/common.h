// Shared helpers for every kernel file. OpenCL C 1.2, fp32 only; no float atomics, no subgroups, no fp16.
#ifndef ENDODEPTH_COMMON_H
#define ENDODEPTH_COMMON_H

// Writes a backward (or accumulating) result: beta == 0 overwrites (the destination may hold garbage, even NaN),
// beta != 0 computes beta * dst + v.
#define ACCUMULATE(dst, beta, v) ((dst) = ((beta) == 0.0f) ? (v) : fma((beta), (dst), (v)))

// Horizontal reductions of a float16 (pairwise halves: a fixed order).
inline float hsum16(const float16 v) {
  const float8 a = v.lo + v.hi;
  const float4 b = a.lo + a.hi;
  const float2 c = b.lo + b.hi;
  return c.lo + c.hi;
}

inline float hmax16(const float16 v) {
  const float8 a = fmax(v.lo, v.hi);
  const float4 b = fmax(a.lo, a.hi);
  const float2 c = fmax(b.lo, b.hi);
  return fmax(c.lo, c.hi);
}

#endif
