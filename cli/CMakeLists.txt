add_executable(endodepth main.cpp common.cpp cmd_devices.cpp cmd_demo.cpp)
target_link_libraries(endodepth PRIVATE endodepth_runtime CLI11::CLI11 endodepth_warnings)
target_compile_definitions(endodepth PRIVATE ENDODEPTH_VERSION="${PROJECT_VERSION}")
install(TARGETS endodepth RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
