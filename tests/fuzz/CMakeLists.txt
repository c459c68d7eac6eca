# Fuzz targets for the file parsers (docs/testing.md, "Fuzzing"): fuzz_targets.cpp holds one entry point per
# parser; endodepth_fuzz (fuzz_main.cpp) is a seeded mutation loop that any compiler builds and CTest runs with a
# short budget per target (label fuzz), after replaying every input in regressions/<target>/.
add_library(endodepth_fuzz_targets STATIC fuzz_targets.cpp)
target_include_directories(endodepth_fuzz_targets PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_fuzz_targets PUBLIC endodepth_data endodepth_runtime PRIVATE endodepth_warnings)

add_executable(endodepth_fuzz fuzz_main.cpp)
target_link_libraries(endodepth_fuzz PRIVATE endodepth_fuzz_targets endodepth_warnings)
target_compile_definitions(endodepth_fuzz PRIVATE
                           ENDODEPTH_FUZZ_REGRESSIONS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/regressions")

set(ENDODEPTH_FUZZ_TARGETS pfm safetensors calib_json stereo_calib middlebury_calib hamlyn_intrinsics)
set(ENDODEPTH_FUZZ_SECONDS 12 CACHE STRING "Mutation budget in seconds of each CTest fuzz test")
set(ENDODEPTH_FUZZ_SEED 1 CACHE STRING "Seed of the CTest fuzz tests")
foreach(target IN LISTS ENDODEPTH_FUZZ_TARGETS)
  add_test(NAME Fuzz.${target}
           COMMAND endodepth_fuzz --target ${target} --seconds ${ENDODEPTH_FUZZ_SECONDS} --seed ${ENDODEPTH_FUZZ_SEED}
                   --out ${CMAKE_CURRENT_BINARY_DIR}/findings)
  set_tests_properties(Fuzz.${target} PROPERTIES LABELS fuzz TIMEOUT 300 ENVIRONMENT "${ENDODEPTH_TEST_ENV}")
endforeach()

# With clang and -DENDODEPTH_LIBFUZZER=ON (every target then carries -fsanitize=fuzzer-no-link,address,undefined,
# see the top-level CMakeLists.txt): one libFuzzer binary per entry point, fuzz_<target>.
if(ENDODEPTH_LIBFUZZER)
  set(entries fuzzPfm fuzzSafetensors fuzzCalibJson fuzzStereoCalib fuzzMiddleburyCalib fuzzHamlynIntrinsics)
  foreach(target entry IN ZIP_LISTS ENDODEPTH_FUZZ_TARGETS entries)
    add_executable(fuzz_${target} libfuzzer_main.cpp)
    target_compile_definitions(fuzz_${target} PRIVATE ENDODEPTH_FUZZ_ENTRY=${entry})
    target_link_libraries(fuzz_${target} PRIVATE endodepth_fuzz_targets endodepth_warnings)
    target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
    list(APPEND ENDODEPTH_LIBFUZZER_BINARIES fuzz_${target})
  endforeach()
  add_custom_target(libfuzzer_all DEPENDS ${ENDODEPTH_LIBFUZZER_BINARIES})
endif()
