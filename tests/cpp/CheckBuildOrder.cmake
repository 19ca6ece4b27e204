# Configures tests/cpp/subproject (the plugin through add_subdirectory, the host's sources in an
# OBJECT library on carta_volume::headers) and asks the build tool what it would run, without
# running it: the host's objects need the bridge's header and not the plugin's cargo build; the
# host's link needs both. Without the header tool (the header from the cargo build), the objects
# would wait for every crate of the plugin, as twelve of CARTA's sources did.
#   cmake -DSOURCE=… -DBINARY=… -DCARTA_VOLUME_DIR=… -P CheckBuildOrder.cmake
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE} -B ${BINARY} -DCARTA_VOLUME_DIR=${CARTA_VOLUME_DIR}
                RESULT_VARIABLE configured OUTPUT_QUIET)
if(NOT configured EQUAL 0)
  message(FATAL_ERROR "the subproject did not configure")
endif()

# A dry run of the link cannot finish (the objects it needs were never compiled), so that one
# goes on past the missing files (-k) and is read for the steps it would run first.
function(dry_run target must_finish out)
  execute_process(COMMAND ${CMAKE_COMMAND} --build ${BINARY} --target ${target} -- -n -k
                  OUTPUT_VARIABLE output ERROR_VARIABLE errors RESULT_VARIABLE ran)
  if(must_finish AND NOT ran EQUAL 0)
    message(FATAL_ERROR "a dry run of ${target} failed:\n${output}${errors}")
  endif()
  set(${out} "${output}" PARENT_SCOPE)
endfunction()

# The comments of the two custom commands (cmake/CartaVolumePlugin.cmake), which every
# generator's dry run prints.
set(header_step "the bridge's C++ header")
set(cargo_step "cargo build (")
dry_run(subproject_host_objects TRUE objects)
string(FIND "${objects}" "${header_step}" header_at)
string(FIND "${objects}" "${cargo_step}" cargo_at)
string(FIND "${objects}" "main.cc" compile_at)
if(header_at EQUAL -1 OR compile_at EQUAL -1)
  message(FATAL_ERROR "the host's objects do not show the header step and the compile: the check reads the wrong output\n${objects}")
endif()
if(NOT cargo_at EQUAL -1)
  message(FATAL_ERROR "the host's objects wait for the plugin's cargo build:\n${objects}")
endif()
dry_run(subproject_host FALSE linked)
string(FIND "${linked}" "${cargo_step}" cargo_at)
if(cargo_at EQUAL -1)
  message(FATAL_ERROR "the host's link does not wait for the plugin's cargo build:\n${linked}")
endif()
message(STATUS "the host's sources compile after the bridge's header, beside the plugin's cargo build")
