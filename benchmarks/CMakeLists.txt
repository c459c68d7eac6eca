find_package(benchmark REQUIRED)
add_executable(endodepth_bench bench_main.cpp)
target_link_libraries(endodepth_bench PRIVATE endodepth_runtime benchmark::benchmark Eigen3::Eigen Threads::Threads
                      endodepth_warnings)
find_package(OpenMP)
if(OpenMP_CXX_FOUND)
  target_link_libraries(endodepth_bench PRIVATE OpenMP::OpenMP_CXX)  # Eigen's multi-threaded GEMM
endif()
# The host references (Eigen) are only fair when compiled for this CPU's vector units (AVX-512 on the anchors' host).
option(ENDODEPTH_BENCH_NATIVE "Compile endodepth_bench with -march=native" ON)
if(ENDODEPTH_BENCH_NATIVE)
  target_compile_options(endodepth_bench PRIVATE -march=native)
endif()
# GCC 12 reports -Wmaybe-uninitialized inside its own AVX-512 intrinsic headers when inlining Eigen's kernels.
target_compile_options(endodepth_bench PRIVATE -Wno-maybe-uninitialized)
