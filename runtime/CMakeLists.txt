# Every .cpp in this folder (one file per concern: ops_<family>.cpp for each op family's host wrappers).
file(GLOB ENDODEPTH_RUNTIME_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(endodepth_runtime STATIC ${ENDODEPTH_RUNTIME_SOURCES})
target_include_directories(endodepth_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_runtime PUBLIC OpenCL::OpenCL fmt::fmt PRIVATE nlohmann_json::nlohmann_json
                      endodepth_warnings)
target_compile_definitions(endodepth_runtime
  PUBLIC CL_TARGET_OPENCL_VERSION=120 CL_HPP_TARGET_OPENCL_VERSION=120 CL_HPP_MINIMUM_OPENCL_VERSION=120
  PRIVATE ENDODEPTH_SOURCE_KERNELS_DIR="${ENDODEPTH_SOURCE_KERNELS_DIR}"
          ENDODEPTH_INSTALL_KERNELS_REL="${ENDODEPTH_INSTALL_KERNELS_REL}"
          ENDODEPTH_SOURCE_MODELS_DIR="${ENDODEPTH_SOURCE_MODELS_DIR}"
          ENDODEPTH_INSTALL_MODELS_REL="${ENDODEPTH_INSTALL_MODELS_REL}")
