# `cmake --install build --prefix P` puts the plugin where find_package(carta_volume) finds it
# (GNUInstallDirs: LIBDIR is lib on Debian's CMake, lib64 on Fedora's):
# P/LIBDIR/libcarta_volume_plugin.a, P/INCLUDEDIR/{carta_volume,carta-volume-bridge,rust}/ and
# P/LIBDIR/cmake/carta_volume/, which defines carta_volume::plugin and carta_volume::headers.
# The prefix is relocatable: nothing in it names this machine's paths, and the config file finds
# HDF5, CFITSIO and TurboJPEG where the consumer has them.

include_guard(GLOBAL)
include(CMakePackageConfigHelpers)
include(GNUInstallDirs)
set(carta_volume_package_dir "${CMAKE_INSTALL_LIBDIR}/cmake/carta_volume")

install(FILES "${CMAKE_CURRENT_BINARY_DIR}/carta_volume/libcarta_volume_plugin.a" DESTINATION ${CMAKE_INSTALL_LIBDIR})
# The archive carries DWARF for all of Rust's standard library and every crate: 511 MB in the
# dev profile (58 MB without), about 200 MB in release with its line tables. Distribution
# packages want it without; a developer who debugs into the plugin installs with it.
option(CARTA_VOLUME_INSTALL_DEBUG_INFO "Install the plugin archive with its debug sections" OFF)
if(NOT CARTA_VOLUME_INSTALL_DEBUG_INFO)
  install(CODE "
    execute_process(COMMAND \"${CARTA_VOLUME_OBJCOPY}\" --strip-debug
                            \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR}/libcarta_volume_plugin.a\"
                    RESULT_VARIABLE stripped)
    if(NOT stripped EQUAL 0)
      message(FATAL_ERROR \"objcopy --strip-debug failed on the installed plugin archive\")
    endif()
  ")
endif()
install(DIRECTORY "${CARTA_VOLUME_SOURCE_DIR}/cpp/include/carta_volume" DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY "${CARTA_VOLUME_GENERATED_INCLUDE}/carta-volume-bridge" "${CARTA_VOLUME_GENERATED_INCLUDE}/rust"
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")

install(TARGETS carta_volume_headers carta_volume_plugin EXPORT carta_volume_targets)
install(EXPORT carta_volume_targets NAMESPACE carta_volume:: DESTINATION ${carta_volume_package_dir})
configure_package_config_file("${CARTA_VOLUME_SOURCE_DIR}/cmake/carta_volumeConfig.cmake.in"
  "${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfig.cmake"
  INSTALL_DESTINATION ${carta_volume_package_dir})
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfigVersion.cmake"
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfig.cmake"
              "${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfigVersion.cmake"
        DESTINATION ${carta_volume_package_dir})
