# endodepth_loss: geometry of depth maps (back-projection, Sobel gradients, normals, disparity <-> depth), the
# Oriented Point loss, STTR's losses, the specularity network's losses (BCE, L1) and the evaluation metrics. Host
# wrappers over kernels/geometry.cl, kernels/oploss.cl (the fused OP loss), kernels/loss.cl and kernels/bce.cl.
add_library(endodepth_loss STATIC
  bce.cpp
  depth.cpp
  geometry.cpp
  metrics.cpp
  oploss.cpp
  rows.cpp
  sttr_loss.cpp
)
target_include_directories(endodepth_loss PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_loss PUBLIC endodepth_runtime PRIVATE endodepth_warnings)
