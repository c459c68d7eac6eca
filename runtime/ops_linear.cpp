// Linear layer: gemm (runtime/gemm.h) + kernels/linear.cl.
#include "runtime/ops_linear.h"

#include <fmt/format.h>

#include <algorithm>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/gemm.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "linear.cl";
constexpr std::size_t kLocal = 64;

}  // namespace

namespace detail {

int columnSumParts(int rows) {
  return std::clamp(rows, 1, 64);
}

void columnSumInto(const cl::Buffer& x, int xoff, int rows, int cols, int ldx, float beta,
                   const cl::Buffer& out, int ooff) {
  if (cols <= 0) return;
  const int parts = columnSumParts(rows);
  const Tensor partials = Tensor::empty({parts, cols});
  // 16 columns per work-item when they divide (colsum_partial16: the same sums, vector loads).
  const bool v16 = cols % 16 == 0;
  const char* name = v16 ? "colsum_partial16" : "colsum_partial";
  launch1d({kFile, name}, static_cast<std::int64_t>(parts) * (v16 ? cols / 16 : cols), kLocal, x, xoff, rows,
           cols, ldx, partials.buffer(), parts);
  launch1d({kFile, "colsum_final"}, cols, kLocal, partials.buffer(), cols, parts, beta, out, ooff);
}

void biasFillRows(const cl::Buffer& b, int boff, const cl::Buffer& y, int cols, int n, int yoff) {
  if (n <= 0) return;
  launch1d({kFile, "bias_fill_rows"}, n, kLocal, b, boff, y, yoff, cols, n);
}

}  // namespace detail

Tensor linear(const Tensor& x, const Tensor& weight, const Tensor& bias) {
  if (!x.defined() || !weight.defined()) throw Error("linear: x or weight is undefined");
  if (x.ndim() < 1)
    throw Error(fmt::format("linear: x must have at least one dimension, got {}", x.shapeStr()));
  if (weight.ndim() != 2)
    throw Error(fmt::format("linear: weight must be [out, in], got {}", weight.shapeStr()));
  const int in = detail::toInt(x.size(-1), "linear");
  const int outf = detail::toInt(weight.size(0), "linear");
  if (weight.size(1) != in) {
    throw Error(fmt::format("linear: x {} has {} input features but weight {} expects {}", x.shapeStr(), in,
                            weight.shapeStr(), weight.size(1)));
  }
  const bool has_bias = bias.defined();
  if (has_bias && bias.shape() != Shape{outf}) {
    throw Error(fmt::format("linear: bias must be [{}], got {}", outf, bias.shapeStr()));
  }
  const int rows = detail::toInt(x.numel() / std::max(in, 1), "linear");
  Shape out_shape = x.shape();
  out_shape.back() = outf;
  Tensor y = Tensor::empty(out_shape);
  const GemmOperand vx = GemmOperand::rowMajor(x.buffer(), rows, in);
  const GemmOperand vwt = GemmOperand::rowMajor(weight.buffer(), outf, in, /*transposed=*/true);
  const GemmOutput vy{&y.buffer(), 0, 0, outf};
  if (has_bias) {
    gemmBias(1, rows, outf, in, 1.0f, vx, vwt, bias.buffer(), 0, vy);
  } else {
    gemm(1, rows, outf, in, 1.0f, vx, vwt, 0.0f, vy);
  }
  if (needsGrad({x, weight, bias})) {
    record("linear", {x, weight, bias}, {y}, [x, weight, bias, rows, in, outf](const std::vector<Tensor>& g) {
      const Tensor& gy = g[0];
      const GemmOperand vg = GemmOperand::rowMajor(gy.buffer(), rows, outf);
      if (x.requiresGrad()) {  // dx = g W
        GradSlot s = gradSlot(x);
        gemm(1, rows, in, outf, 1.0f, vg, GemmOperand::rowMajor(weight.buffer(), outf, in), s.beta,
             GemmOutput{&s.grad.buffer(), 0, 0, in});
      }
      if (weight.requiresGrad()) {  // dW = g^T x
        GradSlot s = gradSlot(weight);
        gemm(1, outf, in, rows, 1.0f, vg.transposed(), GemmOperand::rowMajor(x.buffer(), rows, in), s.beta,
             GemmOutput{&s.grad.buffer(), 0, 0, in});
      }
      if (bias.defined() && bias.requiresGrad()) {  // db = column sums of g
        GradSlot s = gradSlot(bias);
        detail::columnSumInto(gy.buffer(), 0, rows, outf, outf, s.beta, s.grad.buffer(), 0);
      }
    });
  }
  return y;
}

}  // namespace endodepth
