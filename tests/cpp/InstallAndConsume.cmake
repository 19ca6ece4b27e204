# Installs the build tree's plugin into a fresh prefix, builds tests/cpp/consumer against it
# with find_package, and runs it on the test data.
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
run(${CMAKE_COMMAND} -S "${SOURCE}" -B "${WORK}/build" "-DCMAKE_PREFIX_PATH=${WORK}/prefix")
run(${CMAKE_COMMAND} --build "${WORK}/build")
run("${WORK}/build/consumer" "${DATA}")
