// Helpers shared by the CNN kernel files (conv.cl, norm.cl): a fixed-size, fixed-order work-group sum.
#ifndef ENDODEPTH_CNN_COMMON_H
#define ENDODEPTH_CNN_COMMON_H

// Work-group size of every per-channel reduction kernel (the host launches exactly this many work-items per
// channel; it must equal kReduceLocal in runtime/ops_cnn_common.h).
#define CNN_GROUP 64

// Sum of `v` over the work-group (CNN_GROUP work-items, 1-D) in a fixed tree order, so the result is the same
// bits on every run. Every work-item gets the sum. `s` holds CNN_GROUP floats.
inline float group_sum(__local float* s, const float v) {
  const int l = get_local_id(0);
  s[l] = v;
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int h = CNN_GROUP / 2; h > 0; h >>= 1) {
    if (l < h) s[l] += s[l + h];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  const float r = s[0];
  barrier(CLK_LOCAL_MEM_FENCE);
  return r;
}

// Sum over n < N, i < HW of x[(n * C + c) * HW + i] for the work-group's channel c: work-item l takes
// i = l, l + CNN_GROUP, ... in order, then the group sum. Consecutive work-items read consecutive addresses.
inline float channel_sum_of(__local float* s, __global const float* x, const int N, const int C, const int HW,
                            const int c) {
  const int l = get_local_id(0);
  float acc = 0.0f;
  for (int n = 0; n < N; ++n) {
    __global const float* p = x + ((long)n * C + c) * HW;
    for (int i = l; i < HW; i += CNN_GROUP) acc += p[i];
  }
  return group_sum(s, acc);
}

// Row-segment launches: most CNN kernels give each work-item CNN_SEG consecutive elements of one row (the
// innermost axis) and loop over them, which PoCL runs ~10x faster than one element per work-item with 2-D / 3-D
// ranges and per-element index arithmetic. The host launches rows * ceil(len / CNN_SEG) work-items (1-D, local
// 64; kSeg in runtime/ops_cnn_common.h must equal CNN_SEG).
#define CNN_SEG 64

// For work-item q: returns the row (or -1 past the end) and sets [*b, *e) within a row of `len` elements.
inline int seg_row(const int q, const int rows, const int len, int* b, int* e) {
  const int segs = (len + CNN_SEG - 1) / CNN_SEG;
  const int row = q / segs;
  if (row >= rows) return -1;
  *b = (q - row * segs) * CNN_SEG;
  *e = min(*b + CNN_SEG, len);
  return row;
}

#endif
