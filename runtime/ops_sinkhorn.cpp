// Optimal transport: kernels/sinkhorn.cl (iterates kept for the backward). Two variants of the same recursion:
// "group" (one work-group of 64 work-items per sequence, barriers between the passes; GPUs) and "rows" (one
// work-item per sequence vectorised along the rows, no barriers, no transposed copies; CPUs, where PoCL serialises a
// work-group's items and the barrier loops ran scalar). ENDODEPTH_SINKHORN=group|rows overrides the choice.
#include "runtime/ops_sinkhorn.h"

#include <fmt/format.h>

#include <cstdlib>
#include <string>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "sinkhorn.cl";
constexpr std::size_t kGroup = 64;  // SK_LOCAL in sinkhorn.cl

// true: the "rows" variant. Read on every call (cheap), so a test can switch variants.
bool useRows() {
  if (const char* env = std::getenv("ENDODEPTH_SINKHORN"); env != nullptr && *env != '\0') {
    const std::string v = env;
    if (v == "rows") return true;
    if (v == "group") return false;
    throw Error(
        fmt::format("ENDODEPTH_SINKHORN='{}' is not a Sinkhorn variant (expected 'rows' or 'group')", v));
  }
  return Context::global().device().is_cpu;
}

}  // namespace

Tensor optimalTransport(const Tensor& attn, const Tensor& phi, int iters) {
  if (!attn.defined() || !phi.defined()) throw Error("optimalTransport: attn or phi is undefined");
  if (attn.ndim() < 2 || attn.size(-1) != attn.size(-2)) {
    throw Error(fmt::format("optimalTransport: attn must be [..., W, W], got {}", attn.shapeStr()));
  }
  if (phi.numel() != 1)
    throw Error(fmt::format("optimalTransport: phi must have one element, got {}", phi.shapeStr()));
  if (iters < 1) throw Error(fmt::format("optimalTransport: iters must be >= 1, got {}", iters));
  const int W = detail::toInt(attn.size(-1), "optimalTransport");
  if (W < 1) throw Error("optimalTransport: attn is empty");
  const int n = W + 1;
  const int S = detail::toInt(attn.numel() / (static_cast<std::int64_t>(W) * W), "optimalTransport");
  Shape out_shape = attn.shape();
  out_shape[out_shape.size() - 1] = n;
  out_shape[out_shape.size() - 2] = n;
  detail::toInt(static_cast<std::int64_t>(S) * n * n, "optimalTransport");
  Tensor out = Tensor::empty(out_shape);
  Tensor U = Tensor::empty({S, iters + 1, n});
  Tensor V = Tensor::empty({S, iters + 1, n});
  const bool rows = useRows();
  const std::size_t nS = static_cast<std::size_t>(S);
  Tensor ST;
  if (rows) {
    launch1d({kFile, "sinkhorn_fwd_rows"}, nS, 1, attn.buffer(), phi.buffer(), out.buffer(), U.buffer(),
             V.buffer(), W, iters, S);
  } else {
    ST = Tensor::empty({S, n, n});
    launch1d({kFile, "sinkhorn_fwd"}, kGroup * nS, kGroup, attn.buffer(), phi.buffer(), out.buffer(),
             U.buffer(), V.buffer(), ST.buffer(), W, iters);
  }
  if (needsGrad({attn, phi})) {
    record("optimalTransport", {attn, phi}, {out},
           [attn, phi, out, U, V, ST, S, W, n, iters, rows, nS](const std::vector<Tensor>& g) {
             const Tensor DC = Tensor::empty({S, n, n});
             const Tensor DU = Tensor::empty({S, n});
             const Tensor DV = Tensor::empty({S, n});
             const Tensor part = Tensor::empty({S});
             const bool da = attn.requiresGrad();
             GradSlot sa = da ? gradSlot(attn) : GradSlot{DC, 0.0f};
             if (rows) {
               launch1d({kFile, "sinkhorn_bwd_rows"}, nS, 1, attn.buffer(), phi.buffer(), out.buffer(),
                        g[0].buffer(), U.buffer(), V.buffer(), DC.buffer(), DU.buffer(), DV.buffer(), W,
                        iters, S, da ? 1 : 0, sa.beta, sa.grad.buffer(), part.buffer());
             } else {
               const Tensor DR = Tensor::empty({S, n, n});
               launch1d({kFile, "sinkhorn_bwd"}, kGroup * nS, kGroup, attn.buffer(), phi.buffer(),
                        out.buffer(), g[0].buffer(), U.buffer(), V.buffer(), ST.buffer(), DC.buffer(),
                        DR.buffer(), DU.buffer(), DV.buffer(), W, iters, da ? 1 : 0, sa.beta,
                        sa.grad.buffer(), part.buffer());
             }
             if (phi.requiresGrad()) {
               GradSlot sp = gradSlot(phi);
               launch1d({kFile, "sinkhorn_phi_final"}, 1, 1, part.buffer(), S, sp.beta, sp.grad.buffer());
             }
           });
  }
  return out;
}

}  // namespace endodepth
