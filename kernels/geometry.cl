// Geometry of depth maps (docs/design.md, "Losses"; derivation in docs/oploss.md); the Oriented Point (OP) loss
// itself is in kernels/oploss.cl.
//
// Layouts: a depth map is [B, H, W] (row-major, x = column, y = row, 0-based); point images, Sobel gradients and
// normals are planar [B, 3, H, W]. Intrinsics fx, fy, cx, cy in pixels. Every kernel is 1-D over pixels with a
// fixed work-group size chosen by the host; outputs are written by the work-item that owns them (gathers, no
// atomics), so every result is the same bits on every run.
//
// Sobel correlation: Gx(u) = sum_{a,b in -1..1} Sx[a+1][b+1] P(y+a, x+b) with Sx = 1/8 [[-1,0,1],[-2,0,2],[-1,0,1]]
// (a the row offset, b the column offset), so Sx[a+1][b+1] = b (2 - |a|) / 8 and Sy[a+1][b+1] = a (2 - |b|) / 8.
// Gradients are defined on interior pixels only; the one-pixel border gets 0 (and passes no gradient).
#include "common.h"

#define NORMAL_EPS 1e-12f

inline float3 pixel_ray(const int x, const int y, const float fx, const float fy, const float cx, const float cy) {
  return (float3)(((float)x - cx) / fx, ((float)y - cy) / fy, 1.0f);
}

// A ground-truth depth is valid when finite and > 0.
inline int depth_valid(const float d) { return isfinite(d) && d > 0.0f; }

// (OpenCL's abs(int) returns uint, so the magnitude is taken by hand.)
inline float sobel_wx(const int a, const int b) { return (float)(b * (2 - (a < 0 ? -a : a))) * 0.125f; }
inline float sobel_wy(const int a, const int b) { return (float)(a * (2 - (b < 0 ? -b : b))) * 0.125f; }

// n = c / max(|c|, eps); returns |c|.
inline float3 normalise(const float3 c, float* len) {
  *len = length(c);
  return c / fmax(*len, NORMAL_EPS);
}

// Backward of n = c / max(|c|, eps): dc = (g - n <n, g>) / |c| when |c| > eps, else g / eps.
inline float3 normalise_bwd(const float3 g, const float3 n, const float len) {
  return len > NORMAL_EPS ? (g - n * dot(n, g)) / len : g / NORMAL_EPS;
}

inline float3 load3(__global const float* p, const int plane) {
  return (float3)(p[0], p[plane], p[2 * plane]);
}
inline void store3(__global float* p, const int plane, const float3 v) {
  p[0] = v.x;
  p[plane] = v.y;
  p[2 * plane] = v.z;
}

// --- back-projection P = d * ((x - cx) / fx, (y - cy) / fy, 1) ---------------------------------------------------

__kernel void backproject_fwd(__global const float* depth, const int B, const int H, const int W, const float fx,
                              const float fy, const float cx, const float cy, __global float* points) {
  const int i = get_global_id(0);
  const int HW = H * W;
  if (i >= B * HW) return;
  const int b = i / HW, r = i - b * HW, y = r / W, x = r - y * W;
  store3(points + b * 3 * HW + r, HW, depth[i] * pixel_ray(x, y, fx, fy, cx, cy));
}

__kernel void backproject_bwd(__global const float* gpoints, const int B, const int H, const int W, const float fx,
                              const float fy, const float cx, const float cy, const float beta,
                              __global float* gdepth) {
  const int i = get_global_id(0);
  const int HW = H * W;
  if (i >= B * HW) return;
  const int b = i / HW, r = i - b * HW, y = r / W, x = r - y * W;
  const float v = dot(load3(gpoints + b * 3 * HW + r, HW), pixel_ray(x, y, fx, fy, cx, cy));
  ACCUMULATE(gdepth[i], beta, v);
}

// --- Sobel gradients of any [BC, H, W] stack of planes ------------------------------------------------------------

__kernel void sobel_fwd(__global const float* X, const int BC, const int H, const int W, __global float* Gx,
                        __global float* Gy) {
  const int i = get_global_id(0);
  const int HW = H * W;
  if (i >= BC * HW) return;
  const int p = i / HW, r = i - p * HW, y = r / W, x = r - y * W;
  float sx = 0.0f, sy = 0.0f;
  if (x > 0 && y > 0 && x < W - 1 && y < H - 1) {
    __global const float* img = X + p * HW;
    for (int a = -1; a <= 1; ++a) {
      for (int b = -1; b <= 1; ++b) {
        const float v = img[(y + a) * W + (x + b)];
        sx += sobel_wx(a, b) * v;
        sy += sobel_wy(a, b) * v;
      }
    }
  }
  Gx[i] = sx;
  Gy[i] = sy;
}

// dX(v) = sum over interior u = v - (a, b) of Sx[a+1][b+1] gGx(u) + Sy[a+1][b+1] gGy(u).
__kernel void sobel_bwd(__global const float* gGx, __global const float* gGy, const int BC, const int H, const int W,
                        const float beta, __global float* dX) {
  const int i = get_global_id(0);
  const int HW = H * W;
  if (i >= BC * HW) return;
  const int p = i / HW, r = i - p * HW, y = r / W, x = r - y * W;
  float acc = 0.0f;
  for (int a = -1; a <= 1; ++a) {
    const int uy = y - a;
    if (uy < 1 || uy > H - 2) continue;
    for (int b = -1; b <= 1; ++b) {
      const int ux = x - b;
      if (ux < 1 || ux > W - 2) continue;
      const int u = p * HW + uy * W + ux;
      acc += sobel_wx(a, b) * gGx[u] + sobel_wy(a, b) * gGy[u];
    }
  }
  ACCUMULATE(dX[i], beta, acc);
}

// --- normals n = (Gx x Gy) / max(|Gx x Gy|, 1e-12) over [B, 3, H, W] --------------------------------------------

__kernel void normal_fwd(__global const float* Gx, __global const float* Gy, const int B, const int HW,
                         __global float* N) {
  const int i = get_global_id(0);
  if (i >= B * HW) return;
  const int b = i / HW, o = b * 3 * HW + (i - b * HW);
  float len;
  store3(N + o, HW, normalise(cross(load3(Gx + o, HW), load3(Gy + o, HW)), &len));
}

// With c = a x b: da = b x dc, db = dc x a. Writes whichever of dGx / dGy is asked for (write_x, write_y).
__kernel void normal_bwd(__global const float* gN, __global const float* Gx, __global const float* Gy, const int B,
                         const int HW, const int write_x, const float beta_x, __global float* dGx,
                         const int write_y, const float beta_y, __global float* dGy) {
  const int i = get_global_id(0);
  if (i >= B * HW) return;
  const int b = i / HW, o = b * 3 * HW + (i - b * HW);
  const float3 ga = load3(Gx + o, HW), gb = load3(Gy + o, HW);
  float len;
  const float3 n = normalise(cross(ga, gb), &len);
  const float3 dc = normalise_bwd(load3(gN + o, HW), n, len);
  if (write_x) {
    const float3 d = cross(gb, dc);
    ACCUMULATE(dGx[o], beta_x, d.x);
    ACCUMULATE(dGx[o + HW], beta_x, d.y);
    ACCUMULATE(dGx[o + 2 * HW], beta_x, d.z);
  }
  if (write_y) {
    const float3 d = cross(dc, ga);
    ACCUMULATE(dGy[o], beta_y, d.x);
    ACCUMULATE(dGy[o + HW], beta_y, d.y);
    ACCUMULATE(dGy[o + 2 * HW], beta_y, d.z);
  }
}

// --- disparity <-> depth: Z = fB / max(disp + doffs, disp_min); disp = fB / Z - doffs ----------------------------

__kernel void disp_to_depth_fwd(__global const float* disp, const int n, const float fB, const float doffs,
                                const float disp_min, __global float* Z) {
  const int i = get_global_id(0);
  if (i < n) Z[i] = fB / fmax(disp[i] + doffs, disp_min);
}

// Like torch.clamp(min=disp_min): the gradient passes where disp + doffs >= disp_min.
__kernel void disp_to_depth_bwd(__global const float* gZ, __global const float* disp, const int n, const float fB,
                                const float doffs, const float disp_min, const float beta, __global float* ddisp) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float s = disp[i] + doffs;
  const float v = s >= disp_min ? -gZ[i] * fB / (s * s) : 0.0f;
  ACCUMULATE(ddisp[i], beta, v);
}

// Invalid depth (non-finite or <= 0) gives disparity 0 (invalid) and no gradient.
__kernel void depth_to_disp_fwd(__global const float* Z, const int n, const float fB, const float doffs,
                                __global float* disp) {
  const int i = get_global_id(0);
  if (i < n) disp[i] = depth_valid(Z[i]) ? fB / Z[i] - doffs : 0.0f;
}

__kernel void depth_to_disp_bwd(__global const float* gdisp, __global const float* Z, const int n, const float fB,
                                const float beta, __global float* dZ) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float z = Z[i];
  const float v = depth_valid(z) ? -gdisp[i] * fB / (z * z) : 0.0f;
  ACCUMULATE(dZ[i], beta, v);
}
