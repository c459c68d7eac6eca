#include "loss/rows.h"

namespace endodepth::loss_detail {

Tensor rowSums(const Tensor& rows, int R, int n) {
  auto& ctx = Context::global();
  Tensor partials = Tensor::empty({static_cast<std::int64_t>(R) * kRowsPartials});
  Tensor out = Tensor::empty({R});
  cl::Kernel k1 = ctx.kernel("loss.cl", "rows_partial");
  ctx.launch("rows_partial", k1, cl::NDRange(static_cast<std::size_t>(R) * kRowsPartials),
             cl::NDRange(kLocal), rows.buffer(), R, n, partials.buffer());
  cl::Kernel k2 = ctx.kernel("loss.cl", "rows_final");
  ctx.launch("rows_final", k2, cl::NDRange(static_cast<std::size_t>(R)), cl::NDRange(1), partials.buffer(), R,
             out.buffer());
  return out;
}

const Tensor& zeroScalar() {
  static const Tensor z = Tensor::zeros({});
  return z;
}

}  // namespace endodepth::loss_detail
