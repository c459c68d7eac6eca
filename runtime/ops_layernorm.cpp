// LayerNorm: kernels/layernorm.cl.
#include "runtime/ops_layernorm.h"

#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "runtime/ops_linear.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "layernorm.cl";
constexpr std::size_t kLocal = 64;

}  // namespace

Tensor layerNorm(const Tensor& x, const Tensor& gamma, const Tensor& beta, float eps) {
  if (!x.defined() || !gamma.defined() || !beta.defined()) throw Error("layerNorm: an operand is undefined");
  if (x.ndim() < 1) throw Error("layerNorm: x must have at least one dimension");
  const int cols = detail::toInt(x.size(-1), "layerNorm");
  if (gamma.shape() != Shape{cols} || beta.shape() != Shape{cols}) {
    throw Error(fmt::format("layerNorm: gamma {} and beta {} must both be [{}] for x {}", gamma.shapeStr(),
                            beta.shapeStr(), cols, x.shapeStr()));
  }
  if (cols == 0) throw Error("layerNorm: the normalised dimension is empty");
  const int rows = detail::toInt(x.numel() / cols, "layerNorm");
  Tensor y = Tensor::empty(x.shape());
  Tensor mean = Tensor::empty({rows});
  Tensor rstd = Tensor::empty({rows});
  // Rows of a multiple of 16 features run as float16 vectors along the row (layernorm_fwd16, _bwd_dx16).
  const bool v16 = cols % 16 == 0;
  const char* fname = v16 ? "layernorm_fwd16" : "layernorm_fwd";
  launch1d({kFile, fname}, rows, kLocal, x.buffer(), gamma.buffer(), beta.buffer(), y.buffer(), mean.buffer(),
           rstd.buffer(), rows, cols, eps);
  if (needsGrad({x, gamma, beta})) {
    record("layerNorm", {x, gamma, beta}, {y},
           [x, gamma, beta, mean, rstd, rows, cols, v16](const std::vector<Tensor>& g) {
             const Tensor& gy = g[0];
             if (x.requiresGrad()) {
               GradSlot s = gradSlot(x);
               const char* dname = v16 ? "layernorm_bwd_dx16" : "layernorm_bwd_dx";
               launch1d({kFile, dname}, rows, kLocal, gy.buffer(), x.buffer(), gamma.buffer(), mean.buffer(),
                        rstd.buffer(), s.beta, s.grad.buffer(), rows, cols);
             }
             if (gamma.requiresGrad() || beta.requiresGrad()) {
               const int parts = detail::columnSumParts(rows);
               const Tensor pg = Tensor::empty({parts, cols});
               const Tensor pb = Tensor::empty({parts, cols});
               // the same sums, 16 columns per work-item when they divide
               const char* pname = v16 ? "layernorm_bwd_params_partial16" : "layernorm_bwd_params_partial";
               launch1d({kFile, pname}, static_cast<std::int64_t>(parts) * (v16 ? cols / 16 : cols), kLocal,
                        gy.buffer(), x.buffer(), mean.buffer(), rstd.buffer(), rows, cols, pg.buffer(),
                        pb.buffer(), parts);
               for (const auto& [param, part] : {std::pair{gamma, pg}, std::pair{beta, pb}}) {
                 if (!param.requiresGrad()) continue;
                 GradSlot s = gradSlot(param);
                 launch1d({kFile, "colsum_final"}, cols, kLocal, part.buffer(), cols, parts, s.beta,
                          s.grad.buffer(), 0);
               }
             }
           });
  }
  return y;
}

}  // namespace endodepth
