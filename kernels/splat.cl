// Point-cloud rendering by z-buffered square splats (runtime/ops_splat.h), without float atomics: a point's
// depth is positive, so its float bits order as ints and the 32-bit integer atomic_min of OpenCL 1.2 keeps
// the nearest.
//   splat_clear    z and index buffers to INT_MAX
//   splat_depth    per point: z-buffer = min(z-buffer, bits of q.z) over its size x size pixels
//   splat_index    per point: where the z-buffer holds its depth, index buffer = min(index buffer, point index)
//   splat_resolve  per pixel: the winning point's colour, or the background
// Ties in depth go to the lowest point index, so the picture does not depend on the order work-items run in.
// params (17 floats): R row-major (9), t (3), fx, fy, cx, cy, near; q = R p + t, u = round(fx q.x / q.z +
// cx), v = round(fy q.y / q.z + cy); points with q.z <= near are dropped. No contraction into fma, so that a
// host reference with the same float operations lands every point on the same pixel.
#pragma OPENCL FP_CONTRACT OFF
#include "common.h"

#define SPLAT_EMPTY 0x7fffffff

__kernel void splat_clear(__global int* zbuf, __global int* ibuf, const int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  zbuf[i] = SPLAT_EMPTY;
  ibuf[i] = SPLAT_EMPTY;
}

// The point's depth q.z (> near) and pixel (u, v) of its splat's top-left corner; false when behind the near
// plane.
inline bool splat_project(__global const float* pts, const int i, __global const float* prm, float* qz, int* u,
                          int* v) {
  const float px = pts[3 * i], py = pts[3 * i + 1], pz = pts[3 * i + 2];
  const float qx = prm[0] * px + prm[1] * py + prm[2] * pz + prm[9];
  const float qy = prm[3] * px + prm[4] * py + prm[5] * pz + prm[10];
  const float z = prm[6] * px + prm[7] * py + prm[8] * pz + prm[11];
  if (!(z > prm[16])) return false;
  *qz = z;
  *u = (int)round(prm[12] * qx / z + prm[14]);
  *v = (int)round(prm[13] * qy / z + prm[15]);
  return true;
}

// The pixels of point i's splat: pass 0 lowers the z-buffer to its depth, pass 1 (after pass 0 everywhere)
// lowers the index buffer to i where the z-buffer holds its depth.
inline void splat_cover(__global const float* pts, const int i, __global const float* prm, const int W,
                        const int H, const int size, const int pass, __global int* zbuf, __global int* ibuf) {
  float z;
  int u, v;
  if (!splat_project(pts, i, prm, &z, &u, &v)) return;
  const int bits = as_int(z);
  for (int dv = 0; dv < size; ++dv) {
    const int y = v + dv;
    if (y < 0 || y >= H) continue;
    for (int du = 0; du < size; ++du) {
      const int x = u + du;
      if (x < 0 || x >= W) continue;
      if (pass == 0) {
        atomic_min(&zbuf[y * W + x], bits);
      } else if (zbuf[y * W + x] == bits) {
        atomic_min(&ibuf[y * W + x], i);
      }
    }
  }
}

__kernel void splat_depth(__global const float* pts, const int n, __global const float* prm, const int W,
                          const int H, const int size, __global int* zbuf) {
  const int i = get_global_id(0);
  if (i < n) splat_cover(pts, i, prm, W, H, size, 0, zbuf, zbuf);
}

__kernel void splat_index(__global const float* pts, const int n, __global const float* prm, const int W,
                          const int H, const int size, __global int* zbuf, __global int* ibuf) {
  const int i = get_global_id(0);
  if (i < n) splat_cover(pts, i, prm, W, H, size, 1, zbuf, ibuf);
}

// colours: per point 0xRRGGBB as an exact float; out: per pixel the same, `background` where no point landed.
__kernel void splat_resolve(__global const int* ibuf, __global const float* colours, const float background,
                            const int npix, __global float* out) {
  const int p = get_global_id(0);
  if (p >= npix) return;
  const int i = ibuf[p];
  out[p] = i == SPLAT_EMPTY ? background : colours[i];
}
