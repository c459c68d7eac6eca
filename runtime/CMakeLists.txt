add_library(endodepth_runtime STATIC
  autograd.cpp
  buffer_pool.cpp
  context.cpp
  device.cpp
  error.cpp
  kernel_source.cpp
  ops_elementwise.cpp
  ops_gemm.cpp
  ops_reduce.cpp
  optim.cpp
  profiler.cpp
  safetensors.cpp
  tensor.cpp
)
target_include_directories(endodepth_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_runtime PUBLIC OpenCL::OpenCL fmt::fmt PRIVATE nlohmann_json::nlohmann_json
                      endodepth_warnings)
target_compile_definitions(endodepth_runtime
  PUBLIC CL_TARGET_OPENCL_VERSION=120 CL_HPP_TARGET_OPENCL_VERSION=120 CL_HPP_MINIMUM_OPENCL_VERSION=120
  PRIVATE ENDODEPTH_SOURCE_KERNELS_DIR="${ENDODEPTH_SOURCE_KERNELS_DIR}"
          ENDODEPTH_INSTALL_KERNELS_REL="${ENDODEPTH_INSTALL_KERNELS_REL}")
