# Code shared by the commands and their tests: device flags, progress lines and run logs, the specularity stage.
add_library(endodepth_cli_support STATIC common.cpp run_log.cpp cmd_despecular.cpp sttr_step.cpp
            evaluation.cpp  # evaluation: issue 8
            trainer.cpp)    # `train` as a library call: issue 8
target_include_directories(endodepth_cli_support PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_cli_support PUBLIC endodepth_runtime endodepth_nets endodepth_loss endodepth_data CLI11::CLI11 fmt::fmt
                      PRIVATE nlohmann_json::nlohmann_json endodepth_warnings)

# The endodepth command: one cmd_*.cpp per subcommand.
add_executable(endodepth
  main.cpp
  cmd_devices.cpp cmd_selftest.cpp                           # runtime
  cmd_demo.cpp cmd_ablation.cpp                              # the main job and the paper's ablation (issue 8)
  cmd_rectify.cpp cmd_synth.cpp                              # data (issue 5)
  cmd_loss.cpp                                               # losses (issue 4)
  cmd_despecular_train.cpp                                   # specularity (issue 6; `despecular` is in the library)
  cmd_infer.cpp cmd_grad.cpp cmd_init_weights.cpp sttr_cli.cpp  # STTR-light (issue 9)
  cmd_train.cpp                                              # training (issue 8)
  cmd_eval.cpp                                               # evaluation, Table 1 (issue 8)
  cmd_bench.cpp                                              # whole-step benchmarks (issue 7)
)
target_link_libraries(endodepth PRIVATE endodepth_cli_support endodepth_runtime endodepth_nets endodepth_loss
                      endodepth_data CLI11::CLI11 nlohmann_json::nlohmann_json endodepth_warnings)
target_compile_definitions(endodepth PRIVATE ENDODEPTH_VERSION="${PROJECT_VERSION}")
install(TARGETS endodepth RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
