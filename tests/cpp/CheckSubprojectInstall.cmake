# Configures tests/cpp/subproject (the plugin through add_subdirectory) and reads the install
# scripts it generates: by default nothing of the plugin is installed; with
# -DCARTA_VOLUME_INSTALL=ON its archive, headers and package are.
#   cmake -DSOURCE=… -DBINARY=… -DCARTA_VOLUME_DIR=… -P CheckSubprojectInstall.cmake
function(install_rules install_option out)
  execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE} -B ${BINARY} -DCARTA_VOLUME_DIR=${CARTA_VOLUME_DIR}
                          -DCARTA_VOLUME_INSTALL=${install_option}
                  RESULT_VARIABLE configured OUTPUT_QUIET)
  if(NOT configured EQUAL 0)
    message(FATAL_ERROR "the subproject did not configure (CARTA_VOLUME_INSTALL=${install_option})")
  endif()
  file(GLOB_RECURSE scripts "${BINARY}/cmake_install.cmake")
  set(text "")
  foreach(script IN LISTS scripts)
    file(READ ${script} content)
    string(APPEND text "${content}")
  endforeach()
  set(${out} "${text}" PARENT_SCOPE)
endfunction()

install_rules(OFF plain)
foreach(piece libcarta_volume_plugin.a carta_volumeConfig.cmake cpp/include/carta_volume)
  string(FIND "${plain}" "${piece}" at)
  if(NOT at EQUAL -1)
    message(FATAL_ERROR "the host's install would install ${piece} of the plugin")
  endif()
endforeach()
string(FIND "${plain}" "subproject_host" at)
if(at EQUAL -1)
  message(FATAL_ERROR "the host's own install rule is missing: the check reads the wrong scripts")
endif()
install_rules(ON asked)
string(FIND "${asked}" "libcarta_volume_plugin.a" at)
if(at EQUAL -1)
  message(FATAL_ERROR "CARTA_VOLUME_INSTALL=ON did not install the plugin")
endif()
message(STATUS "a host that adds the plugin with add_subdirectory installs none of it unless asked")
