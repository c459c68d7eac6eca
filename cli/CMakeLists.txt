# The endodepth command: one cmd_*.cpp per subcommand (flag parsing, calls into the libraries, printing);
# common.cpp holds the flags every subcommand shares, sttr_cli.cpp those of the STTR-light commands.
add_executable(endodepth
  main.cpp common.cpp sttr_cli.cpp
  cmd_devices.cpp cmd_selftest.cpp                  # runtime
  cmd_demo.cpp cmd_ablation.cpp                     # the main job and the paper's ablation
  cmd_rectify.cpp cmd_synth.cpp                     # data
  cmd_loss.cpp                                      # losses
  cmd_despecular.cpp cmd_despecular_train.cpp       # specularity removal
  cmd_infer.cpp cmd_grad.cpp cmd_init_weights.cpp cmd_export_weights.cpp   # STTR-light
  cmd_train.cpp                                     # training
  cmd_eval.cpp                                      # evaluation (the paper's Table 1)
  cmd_bench.cpp                                     # whole-step benchmarks
  cmd_video.cpp                                     # depth for stereo videos
  cmd_render.cpp                                    # a point cloud's picture
)
target_link_libraries(endodepth PRIVATE endodepth_train endodepth_eval endodepth_specular endodepth_runtime
                      endodepth_nets endodepth_loss endodepth_data endodepth_video CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json
                      endodepth_warnings)
target_compile_definitions(endodepth PRIVATE ENDODEPTH_VERSION="${PROJECT_VERSION}")
install(TARGETS endodepth RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
