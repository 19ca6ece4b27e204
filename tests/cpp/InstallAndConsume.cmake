# Installs the build tree's plugin into a fresh prefix, checks that the package names no path
# of this machine, moves the prefix, builds tests/cpp/consumer against it there with
# find_package, and runs it on the test data.
# cmake -DBUILD=... -DWORK=... -DSOURCE=... -DDATA=... -P InstallAndConsume.cmake
file(REMOVE_RECURSE "${WORK}")
function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE result)
  if(NOT result EQUAL 0)
    message(FATAL_ERROR "failed: ${ARGN}")
  endif()
endfunction()
run(${CMAKE_COMMAND} --install "${BUILD}" --prefix "${WORK}/prefix")
# Installed without debug sections by default (CARTA_VOLUME_INSTALL_DEBUG_INFO).
find_program(READELF readelf)
execute_process(COMMAND ${READELF} -S -W "${WORK}/prefix/lib/libcarta_volume_plugin.a"
  OUTPUT_VARIABLE sections RESULT_VARIABLE result)
if(NOT result EQUAL 0 OR sections MATCHES "\\.debug_info")
  message(FATAL_ERROR "the installed plugin archive still has debug sections")
endif()
# Relocatable: the package names no path of this machine (the build tree, the prefix, the
# system libraries' locations); the consumer's find_package finds those.
file(GLOB_RECURSE package_files "${WORK}/prefix/*.cmake")
foreach(package_file IN LISTS package_files)
  file(READ "${package_file}" text)
  foreach(machine_path "${WORK}" "${BUILD}" "/usr/lib" "/usr/include")
    string(FIND "${text}" "${machine_path}" at)
    if(NOT at EQUAL -1)
      message(FATAL_ERROR "${package_file} names ${machine_path}: the prefix cannot be moved")
    endif()
  endforeach()
endforeach()
# Moved elsewhere, as a package's files are: the consumer builds and runs from the new place.
file(RENAME "${WORK}/prefix" "${WORK}/moved-prefix")
foreach(enables_c OFF ON)
  set(build "${WORK}/build-c-${enables_c}")
  run(${CMAKE_COMMAND} -S "${SOURCE}" -B "${build}" "-DCMAKE_PREFIX_PATH=${WORK}/moved-prefix"
      -DCONSUMER_ENABLES_C=${enables_c})
  run(${CMAKE_COMMAND} --build "${build}")
  run("${build}/consumer" "${DATA}")
endforeach()
