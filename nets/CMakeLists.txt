# Every .cpp in this folder: layers, the STTR-light modules, weight I/O and checkpoints.
file(GLOB ENDODEPTH_NETS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(endodepth_nets STATIC ${ENDODEPTH_NETS_SOURCES})
target_include_directories(endodepth_nets PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_nets PUBLIC endodepth_runtime PRIVATE endodepth_warnings)
