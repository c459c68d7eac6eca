// Matrix products: kernels/gemm.cl (naive) and kernels/gemm_packed.cl (packed / local, runtime/gemm_tuning.h).
//
// Every product is expressed through strided operand views, so transposes and the backward pass need no
// copies: with G = dL/dC,
//   d op(A) = G * op(B)^T      (M x K)    and    d op(B) = op(A)^T * G   (K x N),
// and a transposed operand receives the transpose of that, computed directly as the transposed product.
#include <fmt/format.h>

#include <cstdlib>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/gemm.h"
#include "runtime/gemm_packed.h"
#include "runtime/gemm_tuning.h"
#include "runtime/ops.h"

namespace endodepth {

GemmOperand GemmOperand::rowMajor(const cl::Buffer& buf, int rows, int cols, bool transposed, bool batched,
                                  int offset) {
  // Stored row-major as [rows, cols]; the transposed view reads it as [cols, rows].
  const int sb = batched ? rows * cols : 0;
  return transposed ? GemmOperand{&buf, offset, sb, 1, cols} : GemmOperand{&buf, offset, sb, cols, 1};
}

GemmOperand GemmOperand::transposed() const {
  GemmOperand t = *this;
  std::swap(t.row_stride, t.col_stride);
  return t;
}

namespace {

constexpr const char* kFile = "gemm.cl";
constexpr const char* kPackedFile = "gemm_packed.cl";
constexpr std::size_t kTile = 8;  // 8x8 work-groups for the naive kernel

void launchNaive(int batch, int M, int N, int K, float alpha, const GemmOperand& a, const GemmOperand& b,
                 float beta, const cl::Buffer& c, int c_offset, int c_batch_stride, int ldc) {
  auto& ctx = Context::global();
  ctx.run(
      {kFile, gemm_kernel::kNaive},
      cl::NDRange(static_cast<std::size_t>(N), static_cast<std::size_t>(M), static_cast<std::size_t>(batch)),
      cl::NDRange(kTile, kTile, 1), M, N, K, alpha, *a.buf, a.offset, a.batch_stride, a.row_stride,
      a.col_stride, *b.buf, b.offset, b.batch_stride, b.row_stride, b.col_stride, beta, c, c_offset,
      c_batch_stride, ldc);
}

// The packed paths: pack both operands into zero-padded panels, then either one register tile per work-item
// ("packed", CPUs) or 64 x 64 local-memory tiles per 16 x 16 work-group ("local", GPUs).
const auto sz = [](int v) { return static_cast<std::size_t>(v); };
// Each packing work-item copies a run of kPackRun elements along the operand's contiguous dimension.
constexpr int kPackRun = 16;  // PACK_RUN in gemm_packed.cl
std::size_t runs(int n) {
  return sz((n + kPackRun - 1) / kPackRun);
}

int paddedK(const GemmConfig& cfg, int K) {
  return cfg.variant == "local" ? (K + cfg.kb - 1) / cfg.kb * cfg.kb : K;
}

Tensor packA(const GemmConfig& cfg, int batch, int M, int K, const GemmOperand& a) {
  auto& ctx = Context::global();
  const int Mt = (M + cfg.mr - 1) / cfg.mr, Kp = paddedK(cfg, K);
  Tensor ap = Tensor::empty({batch, Mt * cfg.mr, Kp});
  const bool a_along_k = std::abs(a.col_stride) <= std::abs(a.row_stride);
  ctx.run({kPackedFile, gemm_kernel::kPackA, cfg.buildOptions()},
          a_along_k ? cl::NDRange(runs(Kp), sz(Mt * cfg.mr), sz(batch))
                    : cl::NDRange(runs(Mt * cfg.mr), sz(Kp), sz(batch)),
          cl::NDRange(8, 8, 1), M, K, Kp, *a.buf, a.offset, a.batch_stride, a.row_stride, a.col_stride,
          ap.buffer(), Mt, a_along_k ? 1 : 0);
  return ap;
}

// B(k, n) -> its zero-padded panels bp ([batch, Nt * nr, Kp]).
void packBInto(const GemmConfig& cfg, int batch, int N, int K, const GemmOperand& b, const Tensor& bp) {
  auto& ctx = Context::global();
  const int Nt = (N + cfg.nr - 1) / cfg.nr, Kp = paddedK(cfg, K);
  const bool b_along_k = std::abs(b.row_stride) < std::abs(b.col_stride);
  ctx.run({kPackedFile, gemm_kernel::kPackB, cfg.buildOptions()},
          b_along_k ? cl::NDRange(runs(Kp), sz(Nt * cfg.nr), sz(batch))
                    : cl::NDRange(runs(Nt * cfg.nr), sz(Kp), sz(batch)),
          cl::NDRange(8, 8, 1), N, K, Kp, *b.buf, b.offset, b.batch_stride, b.row_stride, b.col_stride,
          bp.buffer(), Nt, b_along_k ? 1 : 0);
}

// The tiles of C from packed A (batch entries from a_entry on) and packed B (from b_entry on). split: C may
// receive the product as several k-chunk sums (C is overwritten, beta 0, or an internal temporary), which the
// "packed" variant does for K > 2 kChunkK; otherwise the product is added to C in one rounding.
void launchTiles(const GemmConfig& cfg, int batch, int M, int N, int K, float alpha, const Tensor& ap,
                 int a_entry, const Tensor& bp, int b_entry, float beta, const cl::Buffer& c, int c_offset,
                 int c_batch_stride, int ldc, bool split = false, const cl::Buffer* bias = nullptr,
                 int bias_offset = 0) {
  auto& ctx = Context::global();
  const int Mt = (M + cfg.mr - 1) / cfg.mr, Nt = (N + cfg.nr - 1) / cfg.nr, Kp = paddedK(cfg, K);
  const int oap = a_entry * Mt * cfg.mr * Kp, obp = b_entry * Nt * cfg.nr * Kp;
  const std::string opts = cfg.buildOptions();
  if (cfg.variant == "local") {
    if (bias != nullptr)
      throw Error("gemm: the local-memory variant has no bias epilogue (gemmBias fills first)");
    ctx.run({kPackedFile, gemm_kernel::kLocal, opts}, cl::NDRange(sz(Nt * 16), sz(Mt * 16), sz(batch)),
            cl::NDRange(16, 16, 1), M, N, Kp, alpha, ap.buffer(), oap, bp.buffer(), obp, beta, c, c_offset,
            c_batch_stride, ldc, Mt, Nt);
  } else {
    const int chunk = gemmChunkDepth(split, K);
    for (int k0 = 0; k0 < K; k0 += chunk) {
      ctx.run({kPackedFile, gemm_kernel::kTile, opts}, cl::NDRange(sz(Mt), sz(Nt), sz(batch)),
              cl::NDRange(1, 1, 1), M, N, std::min(chunk, K - k0), K, alpha, ap.buffer(), oap + k0 * cfg.mr,
              bp.buffer(), obp + k0 * cfg.nr, k0 == 0 ? beta : 1.0f, bias != nullptr ? *bias : c, bias_offset,
              bias != nullptr && k0 == 0 ? 1 : 0, c, c_offset, c_batch_stride, ldc, Mt, Nt);
    }
  }
}

// bias (the "packed" variant only, beta 0): bias[n] added to every row of the product (see gemm_packed.cl).
void launchPacked(const GemmConfig& cfg, int batch, int M, int N, int K, float alpha, const GemmOperand& a,
                  const GemmOperand& b, float beta, const cl::Buffer& c, int c_offset, int c_batch_stride,
                  int ldc, bool split, const cl::Buffer* bias = nullptr, int bias_offset = 0) {
  auto& ctx = Context::global();
  const std::string opts = cfg.buildOptions();
  const int Mt = (M + cfg.mr - 1) / cfg.mr;
  const int Nt = (N + cfg.nr - 1) / cfg.nr;
  const int Kp = paddedK(cfg, K);
  const auto [direct_a, direct_b] = packedPlan(cfg, batch, M, N, K, a, b);
  if (direct_a) {
    Tensor bp;
    int ob = b.offset, sbb = b.batch_stride, snt = cfg.nr, bs = b.row_stride;
    if (!direct_b) {
      bp = Tensor::empty({batch, Nt * cfg.nr, Kp});
      packBInto(cfg, batch, N, K, b, bp);
      ob = 0;
      sbb = Nt * cfg.nr * Kp;
      snt = cfg.nr * Kp;
      bs = cfg.nr;
    }
    const cl::Buffer& bbuf = direct_b ? *b.buf : bp.buffer();
    const int chunk = gemmChunkDepth(split, K);
    for (int k0 = 0; k0 < K; k0 += chunk) {
      ctx.run({kPackedFile, gemm_kernel::kTileDirectA, opts}, cl::NDRange(sz(Mt), sz(Nt), sz(batch)),
              cl::NDRange(1, 1, 1), M, N, std::min(chunk, K - k0), alpha, *a.buf,
              a.offset + k0 * a.col_stride, a.batch_stride, a.row_stride, a.col_stride, bbuf, ob + k0 * bs,
              sbb, snt, bs, k0 == 0 ? beta : 1.0f, bias != nullptr ? *bias : c, bias_offset,
              bias != nullptr && k0 == 0 ? 1 : 0, c, c_offset, c_batch_stride, ldc, Mt, Nt);
    }
    return;
  }
  const Tensor ap = packA(cfg, batch, M, K, a);
  if (direct_b) {
    ctx.run({kPackedFile, gemm_kernel::kTileDirectB, opts}, cl::NDRange(sz(Mt), sz(Nt), sz(batch)),
            cl::NDRange(1, 1, 1), M, N, K, alpha, ap.buffer(), *b.buf, b.offset, b.batch_stride, b.row_stride,
            beta, bias != nullptr ? *bias : c, bias_offset, bias != nullptr ? 1 : 0, c, c_offset,
            c_batch_stride, ldc, Mt, Nt);
    return;
  }
  const Tensor bp = Tensor::empty({batch, Nt * cfg.nr, Kp});
  packBInto(cfg, batch, N, K, b, bp);
  launchTiles(cfg, batch, M, N, K, alpha, ap, 0, bp, 0, beta, c, c_offset, c_batch_stride, ldc, split, bias,
              bias_offset);
}

// split: C may receive the product in several roundings (see launchTiles).
void launchProduct(int batch, int M, int N, int K, float alpha, const GemmOperand& a, const GemmOperand& b,
                   float beta, const cl::Buffer& c, int c_offset, int c_batch_stride, int ldc, bool split) {
  const GemmConfig& cfg = Context::global().gemmConfig();
  if (cfg.variant == "packed" || cfg.variant == "local") {
    launchPacked(cfg, batch, M, N, K, alpha, a, b, beta, c, c_offset, c_batch_stride, ldc, split);
  } else {
    launchNaive(batch, M, N, K, alpha, a, b, beta, c, c_offset, c_batch_stride, ldc);
  }
}

}  // namespace

PackedPlan packedPlan(const GemmConfig& cfg, int batch, int M, int N, int K, const GemmOperand& a,
                      const GemmOperand& b) {
  const bool local = cfg.variant == "local";
  const int Nt = (N + cfg.nr - 1) / cfg.nr;
  // A row-major B (unit column stride, N a multiple of nr) is read in place instead of packed (a) for thin products
  // when the tuning entry asks for it (M <= direct_b_max_m: no packing pass, but strided rows of B, slower on PoCL
  // for the conv shape, see docs/performance.md), and (b) when consecutive batch entries overlap (a banded operand,
  // entry t starting inside entry t - 1: the attention's relative-position tables), where
  // packing would copy the shared rows once per entry.
  const bool b_in_place_ok =
      !local && b.col_stride == 1 && b.row_stride > 0 && b.batch_stride >= 0 && N % cfg.nr == 0;
  const bool b_overlaps =
      batch > 1 && b.batch_stride > 0 && b.batch_stride < static_cast<std::int64_t>(K) * b.row_stride;
  PackedPlan plan;
  plan.direct_b = b_in_place_ok && (M <= cfg.direct_b_max_m || b_overlaps);
  // A product whose A panels would be read by at most direct_a_max_nt column tiles reads A in place
  // (gemm_tile_direct_a): packing would copy A once for every one or two reads of it.
  // Up to twice that many when A's rows are near each other (|row stride| <= kNearRows floats): measured on PoCL,
  // in place pays for those, while rows far apart (a per-sequence view of the banded products, 192 KiB) are
  // faster packed.
  constexpr int kNearRows = 4096;
  const bool near_rows = std::abs(a.row_stride) <= kNearRows;
  plan.direct_a =
      !local && (Nt <= cfg.direct_a_max_nt || (near_rows && Nt <= 2 * std::int64_t{cfg.direct_a_max_nt}));
  return plan;
}

// Depth of the k-chunks of a deep "packed" product: a chunk of a B panel (32 columns) is 128 KiB, so the tiles
// that share it (mt fastest) find it in L2 instead of streaming the whole panel from memory once per tile row.
constexpr int kChunkK = 1024;

int gemmChunkDepth(bool split, int K) {
  return split && K > 2 * kChunkK ? kChunkK : K;
}

void gemm(int batch, int M, int N, int K, float alpha, const GemmOperand& a, const GemmOperand& b, float beta,
          const GemmOutput& c) {
  if (M <= 0 || N <= 0 || batch <= 0) return;
  auto& ctx = Context::global();
  if (K == 0) {  // an empty sum: C = beta * C
    for (int i = 0; i < (c.batch_stride != 0 ? batch : 1); ++i) {
      ctx.run({kFile, "scale_matrix"}, cl::NDRange(static_cast<std::size_t>(N), static_cast<std::size_t>(M)),
              cl::NDRange(kTile, kTile), M, N, beta, *c.buf, c.offset + i * c.batch_stride, c.ldc);
    }
    return;
  }
  if (c.batch_stride != 0 || batch == 1) {
    launchProduct(batch, M, N, K, alpha, a, b, beta, *c.buf, c.offset, c.batch_stride, c.ldc, beta == 0.0f);
    return;
  }
  // Summed over the batch: entry by entry into a temporary, which is then added to C in one rounding (two
  // identical backward passes then give exactly twice the gradient).
  const Tensor sum = Tensor::empty({M, N});
  for (int i = 0; i < batch; ++i) {
    GemmOperand ai = a, bi = b;
    ai.offset += i * a.batch_stride;
    bi.offset += i * b.batch_stride;
    launchProduct(1, M, N, K, alpha, ai, bi, i == 0 ? 0.0f : 1.0f, sum.buffer(), 0, 0, N, true);
  }
  ctx.run({kFile, "add_matrix"}, cl::NDRange(static_cast<std::size_t>(N), static_cast<std::size_t>(M)),
          cl::NDRange(kTile, kTile), M, N, sum.buffer(), beta, *c.buf, c.offset, c.ldc);
}

void gemmBias(int batch, int M, int N, int K, float alpha, const GemmOperand& a, const GemmOperand& b,
              const cl::Buffer& bias, int bias_offset, const GemmOutput& c) {
  if (M <= 0 || N <= 0 || batch <= 0) return;
  if (batch > 1 && c.batch_stride == 0)
    throw Error("gemmBias: the batch entries need their own outputs (c.batch_stride != 0)");
  auto& ctx = Context::global();
  const GemmConfig& cfg = ctx.gemmConfig();
  if (cfg.variant == "packed" && K > 0) {
    // Not split into k-chunks: one rounding of the whole sum onto the bias, as gemm() with beta 1.
    launchPacked(cfg, batch, M, N, K, alpha, a, b, 0.0f, *c.buf, c.offset, c.batch_stride, c.ldc, false,
                 &bias, bias_offset);
    return;
  }
  // The other variants: C filled with the bias, then the product accumulated into it (the same values).
  for (int i = 0; i < batch; ++i) {
    ctx.run({kFile, "bias_fill_matrix"},
            cl::NDRange(static_cast<std::size_t>(N), static_cast<std::size_t>(M)), cl::NDRange(kTile, kTile),
            M, N, bias, bias_offset, *c.buf, c.offset + i * c.batch_stride, c.ldc);
  }
  gemm(batch, M, N, K, alpha, a, b, 1.0f, c);
}

bool gemmUsesPackedB() {
  const GemmConfig& cfg = Context::global().gemmConfig();
  return cfg.variant == "packed" || cfg.variant == "local";
}

PackedB allocPackedB(int batch, int N, int K) {
  const GemmConfig& cfg = Context::global().gemmConfig();
  if (!gemmUsesPackedB()) throw Error("allocPackedB: the GEMM variant '" + cfg.variant + "' reads no panels");
  PackedB p;
  p.batch = batch;
  p.N = N;
  p.K = K;
  p.nr = cfg.nr;
  p.Nt = (N + cfg.nr - 1) / cfg.nr;
  p.Kp = paddedK(cfg, K);
  p.panels = Tensor::empty({batch, p.Nt * p.nr, std::max(p.Kp, 1)});
  return p;
}

void gemmPackedB(int batch, int M, float alpha, const GemmOperand& a, const PackedB& b, float beta,
                 const GemmOutput& c) {
  const int N = b.N, K = b.K;
  if (M <= 0 || N <= 0 || batch <= 0) return;
  if (K == 0 || batch != b.batch)
    throw Error("gemmPackedB: empty K or a batch that differs from the panels'");
  const GemmConfig& cfg = Context::global().gemmConfig();
  const Tensor ap = packA(cfg, batch, M, K, a);
  if (c.batch_stride != 0 || batch == 1) {
    launchTiles(cfg, batch, M, N, K, alpha, ap, 0, b.panels, 0, beta, *c.buf, c.offset, c.batch_stride,
                c.ldc);
    return;
  }
  // Summed over the batch, as gemm(): entry by entry into a temporary, added to C in one rounding.
  auto& ctx = Context::global();
  const Tensor sum = Tensor::empty({M, N});
  for (int i = 0; i < batch; ++i) {
    launchTiles(cfg, 1, M, N, K, alpha, ap, i, b.panels, i, i == 0 ? 0.0f : 1.0f, sum.buffer(), 0, 0, N,
                true);
  }
  ctx.run({kFile, "add_matrix"}, cl::NDRange(static_cast<std::size_t>(N), static_cast<std::size_t>(M)),
          cl::NDRange(kTile, kTile), M, N, sum.buffer(), beta, *c.buf, c.offset, c.ldc);
}

Tensor matmul(const Tensor& a, const Tensor& b, bool ta, bool tb) {
  if (!a.defined() || !b.defined()) throw Error("matmul: an operand is undefined");
  if (a.ndim() < 2 || a.ndim() > 3 || b.ndim() < 2 || b.ndim() > 3) {
    throw Error(
        fmt::format("matmul: operands must be 2-D or 3-D, got {} and {}", a.shapeStr(), b.shapeStr()));
  }
  const bool a3 = a.ndim() == 3;
  const bool b3 = b.ndim() == 3;
  const int batch = detail::toInt(a3 ? a.size(0) : (b3 ? b.size(0) : 1), "matmul");
  if (a3 && b3 && a.size(0) != b.size(0)) {
    throw Error(fmt::format("matmul: batch sizes differ: {} and {}", a.shapeStr(), b.shapeStr()));
  }
  const int ar = detail::toInt(a.size(-2), "matmul"), ac = detail::toInt(a.size(-1), "matmul");
  const int br = detail::toInt(b.size(-2), "matmul"), bc = detail::toInt(b.size(-1), "matmul");
  const int M = ta ? ac : ar, K = ta ? ar : ac;
  const int Kb = tb ? bc : br, N = tb ? br : bc;
  if (K != Kb) {
    throw Error(fmt::format(
        "matmul: inner dimensions differ: op(a) is {}x{}{}, op(b) is {}x{}{} (shapes {} and {})", M, K,
        ta ? " (transposed)" : "", Kb, N, tb ? " (transposed)" : "", a.shapeStr(), b.shapeStr()));
  }
  const Shape out_shape = (a3 || b3) ? Shape{batch, M, N} : Shape{M, N};
  Tensor c = Tensor::empty(out_shape);
  const GemmOperand va = GemmOperand::rowMajor(a.buffer(), ar, ac, ta, a3);
  const GemmOperand vb = GemmOperand::rowMajor(b.buffer(), br, bc, tb, b3);
  gemm(batch, M, N, K, 1.0f, va, vb, 0.0f, GemmOutput{&c.buffer(), 0, M * N, N});
  if (needsGrad({a, b})) {
    record("matmul", {a, b}, {c},
           [a, b, ta, tb, a3, b3, batch, M, N, K, va, vb](const std::vector<Tensor>& g) {
             const GemmOperand vg =
                 GemmOperand::rowMajor(g[0].buffer(), M, N, false, true);  // G, M x N per batch
             if (a.requiresGrad()) {
               GradSlot s = gradSlot(a);
               const GemmOutput out{&s.grad.buffer(), 0, a3 ? M * K : 0, ta ? M : K};
               if (!ta) {  // dA (M x K) = G * op(B)^T
                 gemm(batch, M, K, N, 1.0f, vg, vb.transposed(), s.beta, out);
               } else {  // dA (K x M) = op(B) * G^T
                 gemm(batch, K, M, N, 1.0f, vb, vg.transposed(), s.beta, out);
               }
             }
             if (b.requiresGrad()) {
               GradSlot s = gradSlot(b);
               const GemmOutput out{&s.grad.buffer(), 0, b3 ? K * N : 0, tb ? K : N};
               if (!tb) {  // dB (K x N) = op(A)^T * G
                 gemm(batch, K, N, M, 1.0f, va.transposed(), vg, s.beta, out);
               } else {  // dB (N x K) = G^T * op(A)
                 gemm(batch, N, K, M, 1.0f, vg.transposed(), va, s.beta, out);
               }
             }
           });
  }
  return c;
}

}  // namespace endodepth
