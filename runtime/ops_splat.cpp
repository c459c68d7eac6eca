// Point-cloud rendering by z-buffered splats: kernels/splat.cl.
#include "runtime/ops_splat.h"

#include <fmt/format.h>

#include <vector>

#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "splat.cl";
constexpr std::size_t kLocal = 64;

}  // namespace

Tensor splatPoints(const Tensor& points, const Tensor& colours, const SplatView& view) {
  if (!points.defined() || points.ndim() != 2 || points.size(1) != 3)
    throw Error(fmt::format("splatPoints: points must be [N, 3], got {}",
                            points.defined() ? points.shapeStr() : "none"));
  if (!colours.defined() || colours.ndim() != 1 || colours.size(0) != points.size(0))
    throw Error(fmt::format("splatPoints: colours must be [{}], got {}", points.size(0),
                            colours.defined() ? colours.shapeStr() : "none"));
  if (view.width < 1 || view.height < 1 || view.size < 1)
    throw Error(
        fmt::format("splatPoints: a {}x{} picture with {}-pixel points", view.width, view.height, view.size));
  const int n = detail::toInt(points.size(0), "splatPoints");
  const int npix = detail::toInt(std::int64_t{view.width} * view.height, "splatPoints");
  std::vector<float> prm(view.R.begin(), view.R.end());
  prm.insert(prm.end(), view.t.begin(), view.t.end());
  prm.insert(prm.end(), {view.fx, view.fy, view.cx, view.cy, view.near});
  const Tensor params = Tensor::fromHost(prm, {static_cast<std::int64_t>(prm.size())});
  // int buffers in float tensors' storage (4 bytes per element either way)
  const Tensor zbuf = Tensor::empty({npix}), ibuf = Tensor::empty({npix});
  Tensor out = Tensor::empty({view.height, view.width});
  launch1d({kFile, "splat_clear"}, npix, kLocal, zbuf.buffer(), ibuf.buffer(), npix);
  if (n > 0) {
    launch1d({kFile, "splat_depth"}, n, kLocal, points.buffer(), n, params.buffer(), view.width, view.height,
             view.size, zbuf.buffer());
    launch1d({kFile, "splat_index"}, n, kLocal, points.buffer(), n, params.buffer(), view.width, view.height,
             view.size, zbuf.buffer(), ibuf.buffer());
  }
  launch1d({kFile, "splat_resolve"}, npix, kLocal, ibuf.buffer(), colours.buffer(), view.background, npix,
           out.buffer());
  return out;
}

}  // namespace endodepth
