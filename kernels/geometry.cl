// Geometry of depth maps and the Oriented Point (OP) loss (DESIGN.md section 6, derivation in docs/oploss.md).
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

// --- OP loss --------------------------------------------------------------------------------------------------------
//
// aux planes (each B*H*W floats, plane p at aux + p * BHW):
//   0-2 predicted normal n^, 3-5 GT normal n, 6-8 predicted Gx^, 9-11 predicted Gy^, 12 |c^|, 13 normal-valid flag.
// terms (summed per segment, see op_terms): 0 valid flag, 1 p2p term, 2 normal-valid flag, 3 alignment term
//   1 - <n^, n>, 4 number of smoothness pairs starting here (right and down neighbours), 5 their sum of
//   1 - <n^(u), n^(u')>.
#define OP_AUX_PLANES 14
#define OP_TERM_ROWS 6

// Normal-valid: interior and all 9 GT pixels of the 3x3 neighbourhood valid (op_normals). The Sobel gradients
// of a point image there: the ray components of the 3 columns and 3 rows computed once, the 9 taps in (a, b)
// order.
// Branch-free (the validity is a select, neighbour indices are clamped into the image), so that PoCL vectorises
// across work-items; valid pixels compute exactly what the branchy form computes (same operations, same order).
__kernel void op_normals(__global const float* pred, __global const float* gt, const int B, const int H,
                         const int W, const float fx, const float fy, const float cx, const float cy,
                         __global float* aux) {
  const int x = get_global_id(0), y = get_global_id(1), b = get_global_id(2);
  if (x >= W) return;
  const int HW = H * W, N = B * HW, r = y * W + x, i = b * HW + r;
  __global const float* g = gt + b * HW;
  __global const float* p = pred + b * HW;
  // Clamped centre, so that the 3 x 3 neighbourhood is inside the image (border pixels are invalid anyway).
  const int xc = clamp(x, 1, max(W - 2, 1)), yc = clamp(y, 1, max(H - 2, 1));
  int ok = x >= 1 && y >= 1 && x <= W - 2 && y <= H - 2;
  if (W < 3 || H < 3) ok = 0;
  float rx[3], ry[3];
  for (int t = 0; t < 3; ++t) {
    rx[t] = ((float)(xc + t - 1) - cx) / fx;
    ry[t] = ((float)(yc + t - 1) - cy) / fy;
  }
  float3 sgx = (float3)(0.0f), sgy = (float3)(0.0f), spx = (float3)(0.0f), spy = (float3)(0.0f);
  for (int a = -1; a <= 1; ++a) {
    for (int c = -1; c <= 1; ++c) {
      const int o = (W < 3 || H < 3) ? r : (yc + a) * W + (xc + c);
      const float dg = g[o], dp = p[o];
      ok = ok & depth_valid(dg);
      const float3 ray = (float3)(rx[c + 1], ry[a + 1], 1.0f);
      const float3 pg = dg * ray, pp = dp * ray;
      const float wx = sobel_wx(a, c), wy = sobel_wy(a, c);
      sgx += wx * pg;
      sgy += wy * pg;
      spx += wx * pp;
      spy += wy * pp;
    }
  }
  float leng, lenp;
  const float3 ng = normalise(cross(sgx, sgy), &leng);
  const float3 np = normalise(cross(spx, spy), &lenp);
  const float3 z = (float3)(0.0f);
  store3(aux + i, N, ok ? np : z);
  store3(aux + 3 * N + i, N, ok ? ng : z);
  store3(aux + 6 * N + i, N, ok ? spx : z);
  store3(aux + 9 * N + i, N, ok ? spy : z);
  aux[12 * N + i] = ok ? lenp : 0.0f;
  aux[13 * N + i] = ok ? 1.0f : 0.0f;
}

// Per-pixel terms, summed per image row (in x order) into partials[t * nrows + row] for the OP_TERM_ROWS terms t,
// row = b H + y; the host sums the B H partials of each term in a fixed order (loss/rows.h), so the per-pixel term
// planes are never written or read back. One work-item per row.
__kernel void op_terms(__global const float* pred, __global const float* gt, __global const float* aux,
                       const int B, const int H, const int W, const float fx, const float fy, const float cx,
                       const float cy, __global float* partials) {
  const int row = get_global_id(0);
  const int nrows = max(B * H, 1);  // the host's partials hold at least one row (zeros for an empty map)
  if (row >= nrows) return;
  if (B * H == 0) {
    for (int t = 0; t < OP_TERM_ROWS; ++t) partials[t] = 0.0f;
    return;
  }
  const int HW = H * W, N = B * HW;
  const int y = row % H;
  const float ry = ((float)y - cy) / fy;
  float t0 = 0.0f, t1 = 0.0f, t2 = 0.0f, t3 = 0.0f, t4 = 0.0f, t5 = 0.0f;
  for (int x = 0, i = row * W; x < W; ++x, ++i) {
    const float dg = gt[i];
    const int valid = depth_valid(dg);
    const float rx = ((float)x - cx) / fx;
    const float p2p = valid ? fabs(pred[i] - dg) * (fabs(rx) + fabs(ry) + 1.0f) : 0.0f;
    const int nv = aux[13 * N + i] != 0.0f;
    float align = 0.0f, pairs = 0.0f, smooth = 0.0f;
    if (nv) {
      const float3 np = load3(aux + i, N);
      align = 1.0f - dot(np, load3(aux + 3 * N + i, N));
      if (x + 1 < W && aux[13 * N + i + 1] != 0.0f) {
        pairs += 1.0f;
        smooth += 1.0f - dot(np, load3(aux + i + 1, N));
      }
      if (y + 1 < H && aux[13 * N + i + W] != 0.0f) {
        pairs += 1.0f;
        smooth += 1.0f - dot(np, load3(aux + i + W, N));
      }
    }
    t0 += valid ? 1.0f : 0.0f;
    t1 += p2p;
    t2 += nv ? 1.0f : 0.0f;
    t3 += align;
    t4 += pairs;
    t5 += smooth;
  }
  partials[row] = t0;
  partials[nrows + row] = t1;
  partials[2 * nrows + row] = t2;
  partials[3 * nrows + row] = t3;
  partials[4 * nrows + row] = t4;
  partials[5 * nrows + row] = t5;
}

// sums: the OP_TERM_ROWS row sums. One work-item. Empty sets give 0.
//   stats = [valid_pixels, valid_normals, pairs, alignment mean, smoothness mean S]
__kernel void op_finalize(__global const float* sums, const float alpha1, const float alpha2, const float beta,
                          __global float* op, __global float* p2p, __global float* n2n, __global float* stats) {
  if (get_global_id(0) != 0) return;
  const float nvalid = sums[0], nnorm = sums[2], npairs = sums[4];
  const float lp = nvalid > 0.0f ? sums[1] / nvalid : 0.0f;
  const float la = nnorm > 0.0f ? sums[3] / nnorm : 0.0f;
  const float ls = npairs > 0.0f ? sums[5] / npairs : 0.0f;
  const float ln = la + beta * ls;
  p2p[0] = lp;
  n2n[0] = ln;
  op[0] = alpha1 * lp + alpha2 * ln;
  stats[0] = nvalid;
  stats[1] = nnorm;
  stats[2] = npairs;
  stats[3] = la;
  stats[4] = ls;
}

// Per-term weights of the backward from the upstream gradients of op, p2p and n2n:
//   w[0] = d/d(p2p term sum), w[1] = d/d(alignment sum), w[2] = d/d(smoothness sum).
__kernel void op_bwd_weights(__global const float* g_op, __global const float* g_p2p, __global const float* g_n2n,
                             __global const float* stats, const float alpha1, const float alpha2, const float beta,
                             __global float* w) {
  if (get_global_id(0) != 0) return;
  const float gp = alpha1 * g_op[0] + g_p2p[0];
  const float gn = alpha2 * g_op[0] + g_n2n[0];
  w[0] = stats[0] > 0.0f ? gp / stats[0] : 0.0f;
  w[1] = stats[1] > 0.0f ? gn / stats[1] : 0.0f;
  w[2] = stats[2] > 0.0f ? gn * beta / stats[2] : 0.0f;
}

// Gradient w.r.t. the predicted Sobel gradients at each normal-valid pixel u:
//   dn^(u) = -w1 n(u) - w2 sum_{u' 4-neighbour of u, normal-valid} n^(u'); dc = normalise_bwd(dn^);
//   dGx^ = Gy^ x dc, dGy^ = dc x Gx^. gG planes: 0-2 dGx^, 3-5 dGy^ (0 where not normal-valid).
__kernel void op_bwd_normals(__global const float* aux, __global const float* w, const int B, const int H,
                             const int W, __global float* gG) {
  const int x = get_global_id(0), y = get_global_id(1), b = get_global_id(2);
  if (x >= W) return;
  const int HW = H * W, N = B * HW, i = b * HW + y * W + x;
  float3 dgx = (float3)(0.0f), dgy = (float3)(0.0f);
  if (aux[13 * N + i] != 0.0f) {
    float3 nb = (float3)(0.0f);
    if (x > 0 && aux[13 * N + i - 1] != 0.0f) nb += load3(aux + i - 1, N);
    if (x + 1 < W && aux[13 * N + i + 1] != 0.0f) nb += load3(aux + i + 1, N);
    if (y > 0 && aux[13 * N + i - W] != 0.0f) nb += load3(aux + i - W, N);
    if (y + 1 < H && aux[13 * N + i + W] != 0.0f) nb += load3(aux + i + W, N);
    const float3 dn = -w[1] * load3(aux + 3 * N + i, N) - w[2] * nb;
    const float3 dc = normalise_bwd(dn, load3(aux + i, N), aux[12 * N + i]);
    const float3 gxp = load3(aux + 6 * N + i, N), gyp = load3(aux + 9 * N + i, N);
    dgx = cross(gyp, dc);
    dgy = cross(dc, gxp);
  }
  store3(gG + i, N, dgx);
  store3(gG + 3 * N + i, N, dgy);
}

// dpred(v) = <dP(v), ray(v)> + w0 sign(pred - gt) (|rx| + |ry| + 1) [v valid], with
//   dP(v) = sum over u = v - (a, b) of Sx[a+1][b+1] dGx^(u) + Sy[a+1][b+1] dGy^(u) (dG is 0 off normal-valid u).
// Branch-free over the 9 taps (clamped indices, the out-of-image taps selected away), so that PoCL vectorises.
__kernel void op_bwd_depth(__global const float* pred, __global const float* gt, __global const float* gG,
                           __global const float* w, const int B, const int H, const int W, const float fx,
                           const float fy, const float cx, const float cy, const float beta,
                           __global float* dpred) {
  const int x = get_global_id(0), y = get_global_id(1), b0 = get_global_id(2);
  if (x >= W) return;
  const int HW = H * W, N = B * HW, base = b0 * HW, i = base + y * W + x;
  float3 dP = (float3)(0.0f);
  for (int a = -1; a <= 1; ++a) {
    const int uy = y - a;
    const int in_y = uy >= 1 && uy <= H - 2;
    const int cy_ = clamp(uy, 0, H - 1);
    for (int b = -1; b <= 1; ++b) {
      const int ux = x - b;
      const int in_x = ux >= 1 && ux <= W - 2;
      const int u = base + cy_ * W + clamp(ux, 0, W - 1);
      const float3 t = sobel_wx(a, b) * load3(gG + u, N) + sobel_wy(a, b) * load3(gG + 3 * N + u, N);
      dP += (in_x && in_y) ? t : (float3)(0.0f);
    }
  }
  const float3 ray = pixel_ray(x, y, fx, fy, cx, cy);
  float v = dot(dP, ray);
  const float dg = gt[i];
  const float p2p = w[0] * sign(pred[i] - dg) * (fabs(ray.x) + fabs(ray.y) + 1.0f);
  v += depth_valid(dg) ? p2p : 0.0f;
  ACCUMULATE(dpred[i], beta, v);
}
