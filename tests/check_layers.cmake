# The include-direction check: each library folder includes only the folders below it, and nothing outside cli/
# includes cli/. Run as a CTest test (Layers.IncludeDirection):
#   cmake -DSOURCE_DIR=<repository root> -P tests/check_layers.cmake
# Fails naming each offending file, line and include.
if(NOT SOURCE_DIR)
  message(FATAL_ERROR "check_layers.cmake: pass -DSOURCE_DIR=<repository root>")
endif()

# Bottom to top: a folder may include its own headers and those of the folders before it.
set(layers runtime data nets loss specular eval train cli)
# Outside the layers: they may include any library, never cli/.
set(library_layers runtime data nets loss specular eval train)
set(clients tests benchmarks)

set(violations "")
set(checked 0)

function(check_folder folder allowed)
  file(GLOB_RECURSE sources "${SOURCE_DIR}/${folder}/*.h" "${SOURCE_DIR}/${folder}/*.cpp")
  list(LENGTH sources nsrc)
  math(EXPR total "${checked} + ${nsrc}")
  set(checked ${total} PARENT_SCOPE)
  foreach(src IN LISTS sources)
    file(STRINGS "${src}" includes REGEX "^[ \t]*#[ \t]*include[ \t]*\"[a-z_]+/")
    foreach(line IN LISTS includes)
      string(REGEX MATCH "\"([a-z_]+)/" _ "${line}")
      set(target "${CMAKE_MATCH_1}")
      # Only the project's own top-level folders count; <system> and "CLI/..." style headers never match here.
      if(NOT IS_DIRECTORY "${SOURCE_DIR}/${target}")
        continue()
      endif()
      list(FIND allowed "${target}" idx)
      if(idx EQUAL -1)
        file(RELATIVE_PATH rel "${SOURCE_DIR}" "${src}")
        string(STRIP "${line}" line)
        string(REPLACE ";" ", " allowed_text "${allowed}")
        list(APPEND violations "${rel}: ${line} (${folder}/ may include only ${allowed_text})")
      endif()
    endforeach()
  endforeach()
  set(violations "${violations}" PARENT_SCOPE)
endfunction()

set(below "")
foreach(layer IN LISTS layers)
  set(allowed ${below} ${layer})
  check_folder(${layer} "${allowed}")
  list(APPEND below ${layer})
endforeach()
foreach(client IN LISTS clients)
  check_folder(${client} "${library_layers};${client}")
endforeach()

if(checked EQUAL 0)
  message(FATAL_ERROR "check_layers.cmake: no source file found under ${SOURCE_DIR}")
endif()
list(LENGTH violations nbad)
if(nbad GREATER 0)
  string(REPLACE ";" "\n  " text "${violations}")
  message(FATAL_ERROR "${nbad} include(s) point up the layers:\n  ${text}")
endif()
string(REPLACE ";" " < " order "${layers}")
message(STATUS "include direction: ${checked} files, every include points down (${order})")
