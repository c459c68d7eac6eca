// Host reference of matmul in double for the GEMM tests: a is [Ba?, r, c], b likewise; a 2-D operand next to a
// 3-D one is shared by every batch entry; ta / tb transpose.
#pragma once

#include <cstdint>
#include <vector>

#include "runtime/tensor.h"

namespace endodepth::testing {

inline std::vector<double> refMatmul(const std::vector<double>& a, const Shape& sa,
                                     const std::vector<double>& b, const Shape& sb, bool ta, bool tb) {
  const bool a3 = sa.size() == 3, b3 = sb.size() == 3;
  const std::int64_t batch = a3 ? sa[0] : (b3 ? sb[0] : 1);
  const std::int64_t ar = sa[sa.size() - 2], ac = sa.back(), br = sb[sb.size() - 2], bc = sb.back();
  const std::int64_t M = ta ? ac : ar, K = ta ? ar : ac, N = tb ? br : bc;
  std::vector<double> c(static_cast<std::size_t>(batch * M * N), 0.0);
  for (std::int64_t z = 0; z < batch; ++z) {
    const double* A = a.data() + (a3 ? z * ar * ac : 0);
    const double* B = b.data() + (b3 ? z * br * bc : 0);
    for (std::int64_t m = 0; m < M; ++m)
      for (std::int64_t n = 0; n < N; ++n) {
        double acc = 0.0;
        for (std::int64_t k = 0; k < K; ++k)
          acc += (ta ? A[k * ac + m] : A[m * ac + k]) * (tb ? B[n * bc + k] : B[k * bc + n]);
        c[static_cast<std::size_t>((z * M + m) * N + n)] = acc;
      }
  }
  return c;
}

}  // namespace endodepth::testing
