find_package(GTest REQUIRED)
include(GoogleTest)

# The test toolkit every kernel test uses: finite-difference gradient checks in double precision, comparison helpers
# that report the worst element, and the reader of PyTorch-generated fixtures (tests/reference/data/*.safetensors).
add_library(endodepth_testing STATIC support/compare.cpp support/gradcheck.cpp support/fixtures.cpp
            support/cli_run.cpp)
target_include_directories(endodepth_testing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_testing PUBLIC endodepth_runtime GTest::gtest Eigen3::Eigen PRIVATE endodepth_warnings)
target_compile_definitions(endodepth_testing PUBLIC
  ENDODEPTH_REFERENCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/reference/data"
  ENDODEPTH_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")

# Guard zones after every pooled device buffer (runtime/buffer_pool.h): each test runs with ENDODEPTH_POOL_GUARD=1
# (commands the tests start inherit it), production runs without; support/pool_guard.cpp, in every test executable,
# checks them after the tests. See docs/testing.md.
option(ENDODEPTH_POOL_GUARD "Run the tests with guard zones after pooled device buffers" ON)
if(ENDODEPTH_POOL_GUARD)
  set(ENDODEPTH_TEST_ENV "ENDODEPTH_POOL_GUARD=1")
else()
  set(ENDODEPTH_TEST_ENV "ENDODEPTH_POOL_GUARD=0")
endif()

# With ENDODEPTH_SANITIZE (a build with ASan + UBSan, top-level CMakeLists.txt) every test, and every endodepth
# command a test starts (it inherits the environment), runs with these options: leaks are reported, except those
# whose stack is in the uninstrumented OpenCL driver (PoCL, its LLVM) or the ICD loader (lsan_suppressions.txt);
# UBSan prints a stack and stops at the first report. See docs/testing.md, "Sanitizers".
if(ENDODEPTH_SANITIZE)
  list(APPEND ENDODEPTH_TEST_ENV
       "ASAN_OPTIONS=detect_leaks=1:check_initialization_order=1"
       "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan_suppressions.txt:print_suppressions=0:use_tls=0"
       "UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
endif()

# endodepth_add_test(<name> SOURCES <files...> [LIBS <targets...>] [LABELS <labels...>])
# One GoogleTest executable; each TEST becomes its own CTest test (discovered when ctest runs).
function(endodepth_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/support/pool_guard.cpp)
  target_link_libraries(${name} PRIVATE endodepth_testing GTest::gtest_main endodepth_warnings ${T_LIBS})
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  # Labels and the environment are set after discovery: gtest_discover_tests' PROPERTIES flattens a list, so only
  # the first label of "LABELS a b" (or the first variable of the environment) would survive.
  set(labels_file "${CMAKE_CURRENT_BINARY_DIR}/${name}_labels.cmake")
  file(WRITE "${labels_file}" "foreach(t IN LISTS ${name}_TESTS)\n"
                              "  set_tests_properties(\"\${t}\" PROPERTIES LABELS \"${T_LABELS}\"\n"
                              "                       ENVIRONMENT \"${ENDODEPTH_TEST_ENV}\")\n"
                              "endforeach()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES "${labels_file}")
endfunction()

# --- runtime ---------------------------------------------------------------------------------------------------------
endodepth_add_test(test_runtime SOURCES runtime/test_device.cpp runtime/test_kernel_source.cpp
                   runtime/test_context.cpp runtime/test_tensor.cpp runtime/test_safetensors.cpp LABELS runtime)
endodepth_add_test(test_autograd SOURCES runtime/test_autograd.cpp LABELS autograd)
endodepth_add_test(test_toolkit SOURCES support/test_toolkit.cpp LABELS toolkit)

# --- kernels ---------------------------------------------------------------------------------------------------------
endodepth_add_test(test_kernels_basic SOURCES kernels/test_elementwise.cpp kernels/test_reduce.cpp
                   kernels/test_gemm.cpp kernels/test_gemm_paths.cpp kernels/test_optim.cpp kernels/test_layout.cpp
                   LABELS kernels)
# Every GEMM variant on this device, not only the one its tuning entry picks (the GPU's local-memory kernel runs on
# PoCL too): the GEMM tests again under ENDODEPTH_GEMM.
# packed:...:a0 never reads A in place, :a100000 always does (gemm_tile_direct_a), with packed or in-place B.
foreach(variant naive local local:8 packed:8x32x4 packed:8x32x4:a0 packed:5x16x3 packed:8x32x4:d256
                packed:5x16x3:d100000 packed:8x32x4:a100000 packed:5x16x3:d100000:a100000)
  string(REPLACE ":" "_" vname "${variant}")
  add_test(NAME GemmVariant.${vname} COMMAND test_kernels_basic --gtest_filter=Gemm*:Shapes/Gemm*)
  set_tests_properties(GemmVariant.${vname} PROPERTIES ENVIRONMENT "ENDODEPTH_GEMM=${variant};${ENDODEPTH_TEST_ENV}"
                                                 LABELS kernels)
endforeach()

# --- kernels: CNN ---------------------------------------------------------------------------------------------------
endodepth_add_test(test_kernels_cnn SOURCES kernels/test_conv.cpp kernels/test_norm.cpp kernels/test_activation.cpp
                   kernels/test_pool.cpp kernels/test_tensor.cpp kernels/test_cnn_blocks.cpp LABELS kernels)

# --- kernels: attention ---------------------------------------------------------------------------------------------
# Transformer and matching ops of STTR-light (linear, LayerNorm, softmax, logsumexp, relative attention, sine
# encoding, optimal transport, disparity regression, std / masked mean); fixtures from reference/gen_attention.py.
endodepth_add_test(test_kernels_attention SOURCES kernels/test_linear.cpp kernels/test_softmax.cpp
                   kernels/test_attention.cpp kernels/test_sinkhorn.cpp LABELS kernels)
# The optimal transport's GPU variant ("group", one work-group per sequence) on PoCL too, whose default is "rows".
add_test(NAME SinkhornVariant.group COMMAND test_kernels_attention --gtest_filter=OptimalTransport*)
set_tests_properties(SinkhornVariant.group PROPERTIES ENVIRONMENT "ENDODEPTH_SINKHORN=group;${ENDODEPTH_TEST_ENV}"
                                               LABELS kernels)

# --- nets ------------------------------------------------------------------------------------------------------------
endodepth_add_test(test_nets SOURCES nets/test_module.cpp nets/test_checkpoint.cpp LIBS endodepth_nets LABELS nets)

# --- command line ----------------------------------------------------------------------------------------------------
endodepth_add_test(test_cli SOURCES cli/test_cli.cpp LABELS cli)

# The bad-input battery (tests/robustness/): one CTest test per case; the fixture is built once per build tree.
endodepth_add_test(test_robustness SOURCES robustness/test_robustness.cpp robustness/fixture.cpp
                   LIBS endodepth_data LABELS robustness)
target_compile_definitions(test_robustness PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>"
  ENDODEPTH_ROBUSTNESS_DIR="${CMAKE_CURRENT_BINARY_DIR}/robustness" ENDODEPTH_KERNELS_SRC="${PROJECT_SOURCE_DIR}/kernels")
add_dependencies(test_robustness endodepth)
target_compile_definitions(test_cli PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_cli endodepth)
# --- train -----------------------------------------------------------------------------------------------------------
# train/trainer.h and `endodepth train` (exact resume, kill during a checkpoint write, non-finite stop, skipped
# samples).
endodepth_add_test(test_train SOURCES train/test_train.cpp LIBS endodepth_train LABELS cli train)
target_compile_definitions(test_train PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_train endodepth)
# Data-parallel training through mpirun (2 ranks, one PoCL thread each); skipped without MPI.
endodepth_add_test(test_distributed SOURCES train/test_distributed.cpp LIBS endodepth_train LABELS cli train mpi)
target_compile_definitions(test_distributed PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>"
                                                    ENDODEPTH_MPIEXEC="${MPIEXEC_EXECUTABLE}")
add_dependencies(test_distributed endodepth)
# The STTR-light objective (train/objective.h) and the prediction helpers (eval/predict.h) shared by train, eval,
# ablation, demo and bench.
endodepth_add_test(test_sttr_step SOURCES train/test_objective.cpp LIBS endodepth_train LABELS train nets)

# --- command line ----------------------------------------------------------------------------------------------------
# `demo` (the Quick start's main job) and `ablation` through the real command, tiny budgets.
endodepth_add_test(test_demo SOURCES cli/test_demo.cpp LIBS nlohmann_json::nlohmann_json LABELS cli train)
target_compile_definitions(test_demo PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_demo endodepth)
# `endodepth bench`: JSON fields of whole STTR-light steps at 128x128 and its argument errors (no speed).
endodepth_add_test(test_bench SOURCES cli/test_bench.cpp LIBS endodepth_nets nlohmann_json::nlohmann_json LABELS cli bench)
target_compile_definitions(test_bench PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_bench endodepth)
# `endodepth video` on a top-bottom MPEG-4 video and image folders made from synthetic pairs (shipped weights).
endodepth_add_test(test_video SOURCES cli/test_video.cpp LIBS endodepth_video nlohmann_json::nlohmann_json LABELS cli video)
target_compile_definitions(test_video PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_video endodepth)
# `endodepth eval --dataset scared-sequence` on keyframe sequences made from synthetic pairs.
endodepth_add_test(test_eval_sequences SOURCES cli/test_eval_sequences.cpp LIBS endodepth_video nlohmann_json::nlohmann_json
                   LABELS cli video)
target_compile_definitions(test_eval_sequences PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_eval_sequences endodepth)

# --- eval ------------------------------------------------------------------------------------------------------------
# eval/evaluation.h and `endodepth eval`: oracle / offset metrics, pixel-weighted merging, SGBM and STTR-light
# through the command, argument errors.
endodepth_add_test(test_eval SOURCES eval/test_eval.cpp LIBS endodepth_eval nlohmann_json::nlohmann_json
                   LABELS cli eval)
target_compile_definitions(test_eval PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_eval endodepth)
# report.html (eval/report.h): structure, escaping, the point data, three.js copied; the page in headless Chromium
# (skipped without a chromium binary), also `eval --report`'s: no error, a drawn canvas.
endodepth_add_test(test_report SOURCES eval/test_report.cpp LIBS endodepth_eval endodepth_data
                   nlohmann_json::nlohmann_json LABELS eval report)
target_compile_definitions(test_report PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_report endodepth)
# eval/ablation.h: means and stds over seeds, the paired bootstrap reproduced on the host, known answers, the
# report and the plot.
endodepth_add_test(test_ablation SOURCES eval/test_ablation.cpp LIBS endodepth_eval LABELS eval)
# Point-cloud splatting on the device against a host reference with the same float operations.
endodepth_add_test(test_cloud_render SOURCES eval/test_cloud_render.cpp LIBS endodepth_eval endodepth_data LABELS eval kernels)
set_source_files_properties(eval/test_cloud_render.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")

# --- data ------------------------------------------------------------------------------------------------------------
endodepth_add_test(test_data SOURCES data/test_io_depth.cpp data/test_calib.cpp data/test_rectify.cpp data/test_fs.cpp
                   data/test_datasets.cpp data/test_synth.cpp data/test_plot.cpp LIBS endodepth_data LABELS data)
# data/scared_sequence.h, data/archive.h: SCARED keyframe sequences made here from synthetic pairs; the GT filter;
# evaluate over sequences.
endodepth_add_test(test_scared_sequence SOURCES data/test_scared_sequence.cpp
                   LIBS endodepth_video endodepth_eval LABELS data video)
# data/visualize.h: colour maps, error maps, PLY.
endodepth_add_test(test_visualize SOURCES data/test_visualize.cpp LIBS endodepth_data LABELS data)
# data/run_log.h: progress lines and CSV logs that survive a resume.
endodepth_add_test(test_run_log SOURCES data/test_run_log.cpp LIBS endodepth_data LABELS data train)
endodepth_add_test(test_data_cli SOURCES data/test_data_cli.cpp LIBS endodepth_data LABELS data)
target_compile_definitions(test_data_cli PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_data_cli endodepth)

# --- loss ------------------------------------------------------------------------------------------------------------
endodepth_add_test(test_loss SOURCES loss/test_geometry.cpp loss/test_oploss.cpp loss/test_sttr_loss.cpp
                   LIBS endodepth_loss LABELS loss)
endodepth_add_test(test_loss_cli SOURCES loss/test_loss_cli.cpp LIBS endodepth_data nlohmann_json::nlohmann_json
                   LABELS loss cli)
target_compile_definitions(test_loss_cli PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_loss_cli endodepth)

# --- specular --------------------------------------------------------------------------------------------------------
# Classical highlight detection/inpainting, the BCE/L1 losses, the two-stage network and the stage
# (specular/stage.h), the despecular commands.
endodepth_add_test(test_specular_classical SOURCES specular/test_specular_classical.cpp LIBS endodepth_specular
                   LABELS specular data)
endodepth_add_test(test_specular_ops SOURCES specular/test_specular_ops.cpp LIBS endodepth_loss
                   LABELS specular kernels)
endodepth_add_test(test_specular_net SOURCES specular/test_specular_net.cpp LIBS endodepth_specular
                   LABELS specular nets)
endodepth_add_test(test_specular_cli SOURCES specular/test_specular_cli.cpp LIBS endodepth_data LABELS specular cli)
target_compile_definitions(test_specular_cli PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_specular_cli endodepth)

# --- nets: STTR ------------------------------------------------------------------------------------------------------
# STTR-light against tests/reference/gen_sttr.py (names, seeded init, weight files, eval outputs, train
# losses and every parameter's gradient).
endodepth_add_test(test_sttr SOURCES nets/test_sttr.cpp LIBS endodepth_nets endodepth_loss endodepth_data
                   nlohmann_json::nlohmann_json LABELS nets)
target_compile_definitions(test_sttr PRIVATE ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>")
add_dependencies(test_sttr endodepth)
# Bounded-memory inference (SttrLight::infer) against forward(), bit for bit.
endodepth_add_test(test_sttr_infer SOURCES nets/test_sttr_infer.cpp LIBS endodepth_nets endodepth_eval endodepth_data
                   LABELS nets)

# --- fuzzing ---------------------------------------------------------------------------------------------------------
# The file parsers under a seeded mutation loop, a few seconds each (tests/fuzz/, label fuzz).
add_subdirectory(fuzz)

# --- layout ----------------------------------------------------------------------------------------------------------
# Every include points down the layers (runtime, data, nets, loss, specular, eval, train, cli); tests/ and
# benchmarks/ include libraries only, never cli/.
add_test(NAME Layers.IncludeDirection
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.cmake)
set_tests_properties(Layers.IncludeDirection PROPERTIES LABELS layout)
