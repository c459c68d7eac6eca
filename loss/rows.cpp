#include "loss/rows.h"

namespace endodepth::loss_detail {

Tensor rowSums(const Tensor& rows, int R, int n) {
  Tensor partials = Tensor::empty({static_cast<std::int64_t>(R) * kRowsPartials});
  Tensor out = Tensor::empty({R});
  launch1d({"loss.cl", "rows_partial"}, static_cast<std::int64_t>(R) * kRowsPartials, kLocal, rows.buffer(),
           R, n, partials.buffer());
  launch1d({"loss.cl", "rows_final"}, R, 1, partials.buffer(), R, out.buffer());
  return out;
}

const Tensor& zeroScalar() {
  static const Tensor z = Tensor::zeros({});
  return z;
}

}  // namespace endodepth::loss_detail
