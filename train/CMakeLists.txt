# endodepth_train: the STTR-light objective (objective.cpp), the training loop with its sampler, augmentations,
# validation and checkpoints (trainer.cpp), the specularity network's training loop (specular_trainer.cpp) and
# whole training / inference steps for benchmarks (whole_step.h), and the ranks of a data-parallel run on MPI
# (distributed.cpp, the only file that includes mpi.h).
add_library(endodepth_train STATIC augment.cpp distributed.cpp objective.cpp sampler.cpp specular_trainer.cpp
                                   trainer.cpp)
target_include_directories(endodepth_train PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endodepth_train PUBLIC endodepth_eval endodepth_specular endodepth_nets endodepth_loss
                      endodepth_data PRIVATE nlohmann_json::nlohmann_json endodepth_warnings)
if(MPI_CXX_FOUND)
  target_link_libraries(endodepth_train PRIVATE MPI::MPI_CXX)
  set_source_files_properties(distributed.cpp PROPERTIES COMPILE_DEFINITIONS ENDODEPTH_HAVE_MPI)
  message(STATUS "endodepth: data-parallel training on MPI ${MPI_CXX_VERSION}")
else()
  message(STATUS "endodepth: no MPI; `train` runs as one process (docs/distributed.md)")
endif()
