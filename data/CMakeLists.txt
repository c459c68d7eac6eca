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
  synth.cpp
  synth_noise.cpp
  synth_raycast.cpp
  visualize.cpp  # depth/error colour maps, PLY (infer, eval)
)
target_include_directories(endodepth_data PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_data
  PUBLIC opencv_core opencv_imgproc opencv_imgcodecs opencv_calib3d opencv_features2d fmt::fmt
  PRIVATE OpenEXR::OpenEXR nlohmann_json::nlohmann_json Eigen3::Eigen Threads::Threads endodepth_warnings)

# endodepth_video: stereo video / image-folder input and H.264 / MPEG-4 output (`endodepth video`), and the
# SCARED keyframe sequences (rgb.mp4 with frame_data.tar.gz and scene_points.tar.gz, read through libarchive),
# on OpenCV's videoio and FFmpeg. A library of its own, so that only what reads or writes video loads FFmpeg
# (and what FFmpeg loads: glib, libsrt, ...).
add_library(endodepth_video STATIC archive.cpp scared_sequence.cpp stereo_video.cpp)
target_include_directories(endodepth_video PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_video PUBLIC endodepth_data opencv_videoio
                      PRIVATE LibArchive::LibArchive nlohmann_json::nlohmann_json endodepth_warnings)
