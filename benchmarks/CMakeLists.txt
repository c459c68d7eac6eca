find_package(benchmark REQUIRED)
add_executable(endodepth_bench bench_main.cpp bench_sttr.cpp)
# endodepth_train: train/whole_step.h (the whole STTR-light steps of bench_sttr.cpp).
target_link_libraries(endodepth_bench PRIVATE endodepth_runtime endodepth_loss endodepth_train
                      benchmark::benchmark Eigen3::Eigen Threads::Threads endodepth_warnings)
# CLBlast as an optional reference (BM_ClBlastGemm): Debian's libclblast-dev; the benchmark is left out without it.
option(ENDODEPTH_BENCH_CLBLAST "Add BM_ClBlastGemm when CLBlast is installed" ON)
if(ENDODEPTH_BENCH_CLBLAST)
  find_package(CLBlast CONFIG QUIET)
  if(CLBlast_FOUND)
    message(STATUS "endodepth_bench: CLBlast ${CLBlast_VERSION} found, BM_ClBlastGemm enabled")
    target_link_libraries(endodepth_bench PRIVATE clblast)
    target_compile_definitions(endodepth_bench PRIVATE ENDODEPTH_HAVE_CLBLAST)
  else()
    message(STATUS "endodepth_bench: CLBlast not found, BM_ClBlastGemm left out")
  endif()
endif()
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
