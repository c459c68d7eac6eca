cmake_minimum_required(VERSION 3.25)
project(endodepth VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Stereo endoscopic depth estimation with STTR-light and the Oriented Point loss, in OpenCL")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(ENDODEPTH_BUILD_TESTS "Build the GoogleTest suite" ON)
option(ENDODEPTH_BUILD_BENCHMARKS "Build the Google Benchmark binary endodepth_bench" ON)
option(ENDODEPTH_WERROR "Treat warnings in our code as errors" OFF)
option(ENDODEPTH_SANITIZE "Build every target with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(ENDODEPTH_LIBFUZZER "With clang: also build the parser fuzz targets as libFuzzer binaries" OFF)

include(GNUInstallDirs)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# OpenCL 1.2 API through the Khronos C++ bindings; the ICD loader picks the driver (PoCL, NVIDIA, ...).
find_package(OpenCL REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
# data/: image and depth I/O, rectification, feature matching (OpenCV); float EXR depth maps (OpenEXR).
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d videoio)
find_package(OpenEXR 3 REQUIRED)
# data/archive: the SCARED sequences' .tar.gz archives (libarchive).
find_package(LibArchive 3 REQUIRED)
# train/distributed: data-parallel training over MPI (docs/distributed.md); optional: without MPI, `train` runs as
# one process and refuses a launch with several ranks.
option(ENDODEPTH_WITH_MPI "Build data-parallel training on MPI when MPI is found" ON)
if(ENDODEPTH_WITH_MPI)
  find_package(MPI COMPONENTS CXX)
endif()

# ASan + UBSan for every target of this project (libraries, endodepth, tests, benchmarks); a UB report aborts.
# Use a build folder of its own; the run-time options the tests get are in tests/CMakeLists.txt (docs/testing.md).
if(ENDODEPTH_SANITIZE)
  set(ENDODEPTH_SANITIZER_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_compile_options(${ENDODEPTH_SANITIZER_FLAGS})
  add_link_options(${ENDODEPTH_SANITIZER_FLAGS})
endif()
# libFuzzer binaries of the parsers (tests/fuzz/): coverage for libFuzzer in every target, ASan + UBSan.
if(ENDODEPTH_LIBFUZZER)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "ENDODEPTH_LIBFUZZER needs clang (e.g. -DCMAKE_CXX_COMPILER=clang++-14)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# Warnings for our own targets only.
add_library(endodepth_warnings INTERFACE)
target_compile_options(endodepth_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wno-missing-field-initializers)
if(ENDODEPTH_WERROR)
  target_compile_options(endodepth_warnings INTERFACE -Werror)
endif()
# GCC's -Wmaybe-uninitialized gives false positives under -fsanitize=address (std::regex, std::function).
if(ENDODEPTH_SANITIZE AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(endodepth_warnings INTERFACE -Wno-maybe-uninitialized)
endif()

# Where the kernels are found at run time: ENDODEPTH_KERNELS, next to the binary (installed layout
# <prefix>/bin/../share/endodepth/kernels), or this source tree.
set(ENDODEPTH_SOURCE_KERNELS_DIR ${CMAKE_SOURCE_DIR}/kernels)
set(ENDODEPTH_INSTALL_KERNELS_REL ${CMAKE_INSTALL_DATADIR}/endodepth/kernels)
# The shipped weights, found the same way (ENDODEPTH_MODELS, <bin>/models, <prefix>/share/endodepth/models, models/).
set(ENDODEPTH_SOURCE_MODELS_DIR ${CMAKE_SOURCE_DIR}/models)
set(ENDODEPTH_INSTALL_MODELS_REL ${CMAKE_INSTALL_DATADIR}/endodepth/models)

# The libraries, each folder including only those above it (tests/check_layers.cmake enforces it).
add_subdirectory(runtime)
add_subdirectory(data)
add_subdirectory(nets)
add_subdirectory(loss)
add_subdirectory(specular)
add_subdirectory(eval)
add_subdirectory(train)
add_subdirectory(cli)

if(ENDODEPTH_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(ENDODEPTH_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()

install(DIRECTORY kernels/ DESTINATION ${ENDODEPTH_INSTALL_KERNELS_REL} FILES_MATCHING PATTERN "*.cl" PATTERN "*.h")
install(DIRECTORY models/ DESTINATION ${ENDODEPTH_INSTALL_MODELS_REL} FILES_MATCHING PATTERN "*.safetensors"
        PATTERN "*.md" PATTERN "training" EXCLUDE)
