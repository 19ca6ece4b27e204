# Builds the bridge crate through cargo and defines carta_volume::plugin: the static library
# (its internals hidden, see HidePluginSymbols.cmake), the headers a host includes and the
# system libraries it needs. Cargo shares one target directory with plain `cargo` builds, so a
# build after `cargo test` compiles only what is new.
#
# Settings: CARTA_VOLUME_CARGO_PROFILE (dev or release; by default release for Release-type
# builds, else dev), CARTA_VOLUME_CARGO_TARGET_DIR (default $CARGO_TARGET_DIR or target/ in the
# source tree), CARTA_VOLUME_CARGO_PACKAGES (more packages to build in the same cargo call),
# CARTA_VOLUME_VENDOR_DIR (build offline from the crates `scripts/vendor DIR` wrote there, as
# distribution builders without network must), CARTA_VOLUME_CARGO_SELECTION (the package selection
# in place of those, for the test suite).

include_guard(GLOBAL)

set(CARTA_VOLUME_SOURCE_DIR "${CMAKE_CURRENT_LIST_DIR}/.." CACHE INTERNAL "")
get_filename_component(CARTA_VOLUME_SOURCE_DIR "${CARTA_VOLUME_SOURCE_DIR}" ABSOLUTE)

find_program(CARGO_EXECUTABLE cargo HINTS "$ENV{CARGO_HOME}/bin" "$ENV{HOME}/.cargo/bin")

if(NOT CARTA_VOLUME_CARGO_PROFILE)
  if(CMAKE_BUILD_TYPE MATCHES "^(Release|RelWithDebInfo|MinSizeRel)$")
    set(CARTA_VOLUME_CARGO_PROFILE release)
  else()
    set(CARTA_VOLUME_CARGO_PROFILE dev)
  endif()
endif()
if(CARTA_VOLUME_CARGO_PROFILE STREQUAL "dev")
  set(profile_dir debug)
else()
  set(profile_dir ${CARTA_VOLUME_CARGO_PROFILE})
endif()
if(NOT CARTA_VOLUME_CARGO_TARGET_DIR)
  if(DEFINED ENV{CARGO_TARGET_DIR})
    set(CARTA_VOLUME_CARGO_TARGET_DIR "$ENV{CARGO_TARGET_DIR}")
  else()
    set(CARTA_VOLUME_CARGO_TARGET_DIR "${CARTA_VOLUME_SOURCE_DIR}/target")
  endif()
endif()
set(CARTA_VOLUME_CARGO_OUTPUT_DIR "${CARTA_VOLUME_CARGO_TARGET_DIR}/${profile_dir}" CACHE INTERNAL "")

# Every cargo call takes these: nothing by default; with a vendored tree, no network and the
# crates.io registry replaced by that folder.
set(CARTA_VOLUME_VENDOR_DIR "" CACHE PATH "Build offline from the crates scripts/vendor wrote to this folder")
set(CARTA_VOLUME_CARGO_OFFLINE "")
set(CARTA_VOLUME_CARGO_SOURCES "")
if(CARTA_VOLUME_VENDOR_DIR)
  get_filename_component(vendor_dir "${CARTA_VOLUME_VENDOR_DIR}" ABSOLUTE)
  file(GLOB vendored_cxx "${vendor_dir}/cxx-[0-9]*")
  if(NOT vendored_cxx)
    message(FATAL_ERROR "CARTA_VOLUME_VENDOR_DIR=${vendor_dir} holds no vendored crates (run scripts/vendor ${vendor_dir})")
  endif()
  set(CARTA_VOLUME_CARGO_OFFLINE --offline)
  set(CARTA_VOLUME_CARGO_SOURCES
      --config "source.crates-io.replace-with=\"carta-volume-vendored\""
      --config "source.carta-volume-vendored.directory=\"${vendor_dir}\"")
  message(STATUS "carta-volume: offline build from the crates in ${vendor_dir}")
endif()

set(bridge_archive "${CARTA_VOLUME_CARGO_OUTPUT_DIR}/libcarta_volume_bridge.a")
set(generated_include "${CMAKE_CURRENT_BINARY_DIR}/carta_volume_generated")
set(CARTA_VOLUME_GENERATED_INCLUDE "${generated_include}" CACHE INTERNAL "")
set(plugin_archive "${CMAKE_CURRENT_BINARY_DIR}/carta_volume/libcarta_volume_plugin.a")
file(MAKE_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}/carta_volume")

set(cargo_packages -p carta-volume-bridge)
foreach(package IN LISTS CARTA_VOLUME_CARGO_PACKAGES)
  list(APPEND cargo_packages -p ${package})
endforeach()
# What the cargo build selects instead of those packages (a list, e.g. "--workspace;--all-targets":
# the test suite's choice, so that cargo resolves features as `cargo test --workspace` did and
# reuses what it built, instead of recompiling wgpu, HDF5 and forty more crates).
set(CARTA_VOLUME_CARGO_SELECTION "" CACHE STRING "cargo's package selection in place of the plugin's packages")
if(CARTA_VOLUME_CARGO_SELECTION)
  set(cargo_packages ${CARTA_VOLUME_CARGO_SELECTION})
endif()

# The bridge's header and cxx's rust/cxx.h, written from bridge/src/lib.rs alone by a small tool
# (cxx-gen, the generator inside cxx-build) before the plugin's cargo build: a host's sources
# that include them (twelve of CARTA's) compile while cargo builds the rest, not after it. The
# tool rewrites a header only when its text changes, so nothing recompiles for nothing.
set(bridge_headers "${generated_include}/carta-volume-bridge/src/lib.rs.h" "${generated_include}/rust/cxx.h")
add_custom_command(
  OUTPUT ${bridge_headers}
  COMMAND ${CMAKE_COMMAND} -E env CARGO_TARGET_DIR=${CARTA_VOLUME_CARGO_TARGET_DIR}
          ${CARGO_EXECUTABLE} run --quiet --locked ${CARTA_VOLUME_CARGO_OFFLINE} ${CARTA_VOLUME_CARGO_SOURCES}
          --profile ${CARTA_VOLUME_CARGO_PROFILE} -p carta-volume-bridge-header --
          "${CARTA_VOLUME_SOURCE_DIR}/bridge/src/lib.rs" "${generated_include}"
  DEPENDS "${CARTA_VOLUME_SOURCE_DIR}/bridge/src/lib.rs" "${CARTA_VOLUME_SOURCE_DIR}/bridge/header/src/main.rs"
          "${CARTA_VOLUME_SOURCE_DIR}/Cargo.lock"
  WORKING_DIRECTORY "${CARTA_VOLUME_SOURCE_DIR}"
  COMMENT "the bridge's C++ header"
  VERBATIM)
add_custom_target(carta_volume_bridge_header DEPENDS ${bridge_headers})

# Always run: cargo decides what is out of date, and leaves its outputs untouched when nothing is.
# After the header: both take cargo's lock on the target directory, and the header's turn is short.
add_custom_target(carta_volume_cargo ALL
  COMMAND ${CMAKE_COMMAND} -E env CARGO_TARGET_DIR=${CARTA_VOLUME_CARGO_TARGET_DIR}
          ${CARGO_EXECUTABLE} build --locked ${CARTA_VOLUME_CARGO_OFFLINE} ${CARTA_VOLUME_CARGO_SOURCES}
          --profile ${CARTA_VOLUME_CARGO_PROFILE} ${cargo_packages}
  WORKING_DIRECTORY "${CARTA_VOLUME_SOURCE_DIR}"
  BYPRODUCTS "${bridge_archive}"
  COMMENT "cargo build (${CARTA_VOLUME_CARGO_PROFILE}): ${cargo_packages}"
  USES_TERMINAL
  VERBATIM)
add_dependencies(carta_volume_cargo carta_volume_bridge_header)

find_program(CARTA_VOLUME_OBJCOPY NAMES objcopy)
find_program(CARTA_VOLUME_NM NAMES nm)
foreach(tool CARGO_EXECUTABLE CARTA_VOLUME_OBJCOPY CARTA_VOLUME_NM)
  if(NOT ${tool})
    message(FATAL_ERROR "${tool}: not found (cargo, objcopy and nm are needed to build the plugin)")
  endif()
endforeach()
add_custom_command(
  OUTPUT "${plugin_archive}"
  COMMAND ${CMAKE_COMMAND} -DINPUT=${bridge_archive} -DOUTPUT=${plugin_archive}
          -DLINKER=${CMAKE_LINKER} -DOBJCOPY=${CARTA_VOLUME_OBJCOPY} -DNM=${CARTA_VOLUME_NM}
          -DAR=${CMAKE_AR} -P "${CARTA_VOLUME_SOURCE_DIR}/cmake/HidePluginSymbols.cmake"
  DEPENDS "${bridge_archive}" carta_volume_cargo "${CARTA_VOLUME_SOURCE_DIR}/cmake/HidePluginSymbols.cmake"
          "${CARTA_VOLUME_SOURCE_DIR}/cmake/PluginApi.cmake"
  COMMENT "hiding the plugin's internal symbols")
add_custom_target(carta_volume_plugin_archive ALL DEPENDS "${plugin_archive}")
set(CARTA_VOLUME_PLUGIN_ARCHIVE "${plugin_archive}" CACHE INTERNAL "")

# What the plugin's Rust code links dynamically: the system HDF5 (shared with the host, one
# copy, thread-safe build), CFITSIO, wcslib (the one casacore, and so CARTA, links too),
# libjpeg-turbo's TurboJPEG API, and the C runtime pieces the Rust standard library uses.
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(PkgConfig REQUIRED)
pkg_check_modules(CARTA_VOLUME_CFITSIO REQUIRED cfitsio)
pkg_check_modules(CARTA_VOLUME_WCSLIB REQUIRED wcslib)
pkg_check_modules(CARTA_VOLUME_TURBOJPEG REQUIRED libturbojpeg)
find_package(Threads REQUIRED)

include(GNUInstallDirs)
# carta_volume::headers: the plugin's headers alone, waiting only for the bridge's header. Sources
# compiled through it (an OBJECT library) start while cargo builds; carta_volume::plugin, which
# the final link needs, waits for the archive.
add_library(carta_volume_headers INTERFACE)
target_include_directories(carta_volume_headers INTERFACE
  "$<BUILD_INTERFACE:${CARTA_VOLUME_SOURCE_DIR}/cpp/include>"
  "$<BUILD_INTERFACE:${generated_include}>"
  "$<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>")
target_compile_features(carta_volume_headers INTERFACE cxx_std_17)
add_dependencies(carta_volume_headers carta_volume_bridge_header)
set_target_properties(carta_volume_headers PROPERTIES EXPORT_NAME headers)
add_library(carta_volume::headers ALIAS carta_volume_headers)

add_library(carta_volume_plugin INTERFACE)
# Installed, the system libraries are named by targets that the package's config file defines
# on the consumer's machine (cmake/carta_volumeConfig.cmake.in), never by this machine's paths:
# a prefix built here must work where HDF5 lives elsewhere.
target_link_libraries(carta_volume_plugin INTERFACE
  carta_volume_headers
  "$<BUILD_INTERFACE:${plugin_archive}>"
  "$<INSTALL_INTERFACE:\${_IMPORT_PREFIX}/${CMAKE_INSTALL_LIBDIR}/libcarta_volume_plugin.a>"
  "$<BUILD_INTERFACE:${HDF5_C_LIBRARIES};${CARTA_VOLUME_CFITSIO_LINK_LIBRARIES};${CARTA_VOLUME_WCSLIB_LINK_LIBRARIES};${CARTA_VOLUME_TURBOJPEG_LINK_LIBRARIES}>"
  "$<INSTALL_INTERFACE:carta_volume::system_libraries>"
  Threads::Threads ${CMAKE_DL_LIBS} m)
add_dependencies(carta_volume_plugin carta_volume_plugin_archive)
set_target_properties(carta_volume_plugin PROPERTIES EXPORT_NAME plugin)
add_library(carta_volume::plugin ALIAS carta_volume_plugin)
