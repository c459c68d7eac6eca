# endodepth_data: dataset readers, rectification, calibration checks, the synthetic endoscopic generator,
# image/depth I/O, run logs (progress lines, CSV) and plots. Host-only (OpenCV, OpenEXR, Eigen); it uses
# runtime/error.h for endodepth::Error and nothing else from runtime/, so it never touches OpenCL.
add_library(endodepth_data STATIC
  calib.cpp
  datasets.cpp
  fs.cpp
  image_io.cpp
  io_depth.cpp
  plot.cpp
  rectify.cpp
  run_log.cpp
  sanity.cpp
  stereo_video.cpp  # stereo video / image-folder input, MPEG-4 output (video)
  synth.cpp
  synth_noise.cpp
  synth_raycast.cpp
  visualize.cpp  # depth/error colour maps, PLY (infer, eval)
)
target_include_directories(endodepth_data PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_data
  PUBLIC ${OpenCV_LIBS} fmt::fmt
  PRIVATE OpenEXR::OpenEXR nlohmann_json::nlohmann_json Eigen3::Eigen Threads::Threads endodepth_warnings)
