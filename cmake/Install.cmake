# `cmake --install build --prefix P` puts the plugin where find_package(carta_volume) finds it:
# P/lib/libcarta_volume_plugin.a, P/include/{carta_volume,carta-volume-bridge,rust}/ and
# P/lib/cmake/carta_volume/, which defines carta_volume::plugin.

include_guard(GLOBAL)
include(CMakePackageConfigHelpers)

install(FILES "${CMAKE_CURRENT_BINARY_DIR}/carta_volume/libcarta_volume_plugin.a" DESTINATION lib)
# The archive carries DWARF for all of Rust's standard library and every crate: 511 MB in the
# dev profile (58 MB without), about 200 MB in release with its line tables. Distribution
# packages want it without; a developer who debugs into the plugin installs with it.
option(CARTA_VOLUME_INSTALL_DEBUG_INFO "Install the plugin archive with its debug sections" OFF)
if(NOT CARTA_VOLUME_INSTALL_DEBUG_INFO)
  install(CODE "
    execute_process(COMMAND \"${CARTA_VOLUME_OBJCOPY}\" --strip-debug
                            \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/lib/libcarta_volume_plugin.a\"
                    RESULT_VARIABLE stripped)
    if(NOT stripped EQUAL 0)
      message(FATAL_ERROR \"objcopy --strip-debug failed on the installed plugin archive\")
    endif()
  ")
endif()
install(DIRECTORY "${CARTA_VOLUME_SOURCE_DIR}/cpp/include/carta_volume" DESTINATION include)
# cxx-build leaves symbolic links to these in the cargo target directory; install copies the
# files they point to (a copied link would dangle).
foreach(header "carta-volume-bridge/src/lib.rs.h" "rust/cxx.h")
  get_filename_component(header_dir "${header}" DIRECTORY)
  install(CODE "
    get_filename_component(resolved \"${CARTA_VOLUME_CARGO_TARGET_DIR}/cxxbridge/${header}\" REALPATH)
    file(INSTALL DESTINATION \"\${CMAKE_INSTALL_PREFIX}/include/${header_dir}\" TYPE FILE FILES \"\${resolved}\")
  ")
endforeach()

install(TARGETS carta_volume_plugin EXPORT carta_volume_targets)
install(EXPORT carta_volume_targets NAMESPACE carta_volume:: DESTINATION lib/cmake/carta_volume)
file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfig.cmake"
  "include(CMakeFindDependencyMacro)\n"
  "find_dependency(Threads)\n"
  "include(\"\${CMAKE_CURRENT_LIST_DIR}/carta_volume_targets.cmake\")\n")
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfigVersion.cmake"
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfig.cmake"
              "${CMAKE_CURRENT_BINARY_DIR}/carta_volumeConfigVersion.cmake"
        DESTINATION lib/cmake/carta_volume)
