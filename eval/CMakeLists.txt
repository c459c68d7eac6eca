# endodepth_eval: STTR-light inference on a rectified pair and per-frame metrics (predict.cpp), and the evaluation
# of a stereo method on a dataset with GT (evaluation.cpp: STTR-light and the StereoSGBM baseline, metrics merged
# per sequence and over ALL, metrics.json / .csv, frames.csv, error maps, point clouds, tables); report.html with
# its 3D view of the point clouds (report.cpp); the statistics of a multi-seed ablation (ablation.cpp).
add_library(endodepth_eval STATIC ablation.cpp cloud_render.cpp evaluation.cpp predict.cpp report.cpp)
target_include_directories(endodepth_eval PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_eval PUBLIC endodepth_specular endodepth_nets endodepth_loss endodepth_data
                      PRIVATE nlohmann_json::nlohmann_json endodepth_warnings)
# Where report.html's three.js is copied from at run time (ENDODEPTH_THREE_JS overrides it): Debian's libjs-three.
set(ENDODEPTH_THREE_JS_DIR "/usr/share/javascript/three" CACHE PATH
    "Folder with three.min.js and examples/js/controls/OrbitControls.js (three.js r111, libjs-three)")
target_compile_definitions(endodepth_eval PRIVATE ENDODEPTH_THREE_JS_DIR="${ENDODEPTH_THREE_JS_DIR}")
