// Average pooling: kernels/pool.cl.
#include "runtime/ops_pool.h"

#include "runtime/autograd.h"
#include "runtime/ops_cnn_common.h"

namespace endodepth {

Tensor avgPool2d(const Tensor& x, int k) {
  constexpr const char* op = "avgPool2d";
  constexpr const char* file = "pool.cl";
  cnn::require4d(op, x, "input");
  if (k < 1) throw Error(fmt::format("avgPool2d: kernel size {} must be positive", k));
  const int NC = cnn::toInt(x.size(0) * x.size(1), op);
  const int H = cnn::toInt(x.size(2), op), W = cnn::toInt(x.size(3), op);
  const int Ho = H / k, Wo = W / k;
  if (Ho < 1 || Wo < 1) {
    throw Error(
        fmt::format("avgPool2d: kernel {} larger than the {}x{} planes of {}", k, H, W, x.shapeStr()));
  }
  Tensor y = Tensor::empty({x.size(0), x.size(1), Ho, Wo});
  cnn::launchRows(file, "avgpool_fwd", std::int64_t{NC} * Ho, Wo, x.buffer(), H, W, k, Ho, Wo, y.buffer());
  if (needsGrad({x})) {
    record(op, {x}, {y}, [x = x.gradHandle(), NC, H, W, k, Ho, Wo](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      cnn::launchRows(file, "avgpool_bwd", std::int64_t{NC} * H, W, g[0].buffer(), H, W, k, Ho, Wo, s.beta,
                      s.grad.buffer());
    });
  }
  return y;
}

}  // namespace endodepth
