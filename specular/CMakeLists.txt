# endodepth_specular: specular highlight removal. classical.cpp: OpenCV detection + inpainting (host only);
# net.cpp: the two-stage network (mask U-Net, then restoration U-Net) and its losses; stage.cpp: the pipeline stage
# that the commands apply to both views (none, classical or net).
add_library(endodepth_specular STATIC classical.cpp net.cpp stage.cpp)
target_include_directories(endodepth_specular PUBLIC ${PROJECT_SOURCE_DIR})
# cv::inpaint lives in OpenCV's photo module.
find_package(OpenCV 4 REQUIRED COMPONENTS photo)
target_link_libraries(endodepth_specular PUBLIC endodepth_nets endodepth_loss endodepth_data opencv_photo
                      PRIVATE endodepth_warnings)
