// Matrix products: kernels/gemm.cl.
//
// Every product is expressed through strided operand views, so transposes and the backward pass need no copies:
// with G = dL/dC,
//   d op(A) = G * op(B)^T      (M x K)    and    d op(B) = op(A)^T * G   (K x N),
// and a transposed operand receives the transpose of that, computed directly as the transposed product.
#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "gemm.cl";
constexpr std::size_t kTile = 8;  // 8x8 work-groups for the naive kernel

// A matrix operand: element (r, c) of batch b is at buffer[offset + b * sb + r * sr + c * sc].
struct View {
  const cl::Buffer* buf;
  int offset;
  int sb, sr, sc;
};

View viewOf(const Tensor& t, int rows, int cols, bool transposed, bool batched) {
  // Stored row-major as [rows, cols] (or [cols, rows] when transposed).
  const int sb = batched ? rows * cols : 0;
  return transposed ? View{&t.buffer(), 0, sb, 1, rows} : View{&t.buffer(), 0, sb, cols, 1};
}

View swapped(View v) {  // the transpose of a view
  std::swap(v.sr, v.sc);
  return v;
}

// C[b] (M x N, contiguous, batch stride M*N) = alpha * A[b] * B[b] + beta * C[b]. When a gradient goes to an operand
// shared by all batch entries (C batch stride 0), the batches are accumulated one launch after the other, in order.
void gemmInto(int batch, int M, int N, int K, float alpha, const View& a, const View& b, float beta, const Tensor& c,
              bool c_shared) {
  auto& ctx = Context::global();
  cl::Kernel k = ctx.kernel(kFile, "gemm_naive");
  const cl::NDRange local(kTile, kTile, 1);
  if (!c_shared || batch == 1) {
    ctx.launch("gemm_naive", k, cl::NDRange(static_cast<std::size_t>(N), static_cast<std::size_t>(M),
                                            static_cast<std::size_t>(batch)),
               local, M, N, K, alpha, *a.buf, a.offset, a.sb, a.sr, a.sc, *b.buf, b.offset, b.sb, b.sr, b.sc, beta,
               c.buffer(), 0, c_shared ? 0 : M * N);
    return;
  }
  for (int i = 0; i < batch; ++i) {
    ctx.launch("gemm_naive", k, cl::NDRange(static_cast<std::size_t>(N), static_cast<std::size_t>(M), 1), local, M, N,
               K, alpha, *a.buf, a.offset + i * a.sb, 0, a.sr, a.sc, *b.buf, b.offset + i * b.sb, 0, b.sr, b.sc,
               i == 0 ? beta : 1.0f, c.buffer(), 0, 0);
  }
}

}  // namespace

Tensor matmul(const Tensor& a, const Tensor& b, bool ta, bool tb) {
  if (!a.defined() || !b.defined()) throw Error("matmul: an operand is undefined");
  if (a.ndim() < 2 || a.ndim() > 3 || b.ndim() < 2 || b.ndim() > 3) {
    throw Error(fmt::format("matmul: operands must be 2-D or 3-D, got {} and {}", a.shapeStr(), b.shapeStr()));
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
    throw Error(fmt::format("matmul: inner dimensions differ: op(a) is {}x{}{}, op(b) is {}x{}{} (shapes {} and {})", M,
                            K, ta ? " (transposed)" : "", Kb, N, tb ? " (transposed)" : "", a.shapeStr(),
                            b.shapeStr()));
  }
  const Shape out_shape = (a3 || b3) ? Shape{batch, M, N} : Shape{M, N};
  Tensor c = Tensor::empty(out_shape);
  const View va = viewOf(a, M, K, ta, a3);
  const View vb = viewOf(b, K, N, tb, b3);
  if (M > 0 && N > 0) {
    if (K == 0) {
      fillInto(c, 0.0f);
    } else {
      gemmInto(batch, M, N, K, 1.0f, va, vb, 0.0f, c, false);
    }
  }
  if (needsGrad({a, b})) {
    record("matmul", {a, b}, {c}, [a, b, ta, tb, a3, b3, batch, M, N, K, va, vb](const std::vector<Tensor>& g) {
      const View vg{&g[0].buffer(), 0, M * N, N, 1};  // G as an M x N view
      if (a.requiresGrad()) {
        GradSlot s = gradSlot(a);
        if (!ta) {  // dA (M x K) = G * op(B)^T
          gemmInto(batch, M, K, N, 1.0f, vg, swapped(vb), s.beta, s.grad, !a3);
        } else {  // dA (K x M) = op(B) * G^T
          gemmInto(batch, K, M, N, 1.0f, vb, swapped(vg), s.beta, s.grad, !a3);
        }
      }
      if (b.requiresGrad()) {
        GradSlot s = gradSlot(b);
        if (!tb) {  // dB (K x N) = op(A)^T * G
          gemmInto(batch, K, N, M, 1.0f, swapped(va), vg, s.beta, s.grad, !b3);
        } else {  // dB (N x K) = G^T * op(A)
          gemmInto(batch, N, K, M, 1.0f, swapped(vg), va, s.beta, s.grad, !b3);
        }
      }
    });
  }
  return c;
}

}  // namespace endodepth
