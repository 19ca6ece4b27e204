# carta-volume for C++ hosts: the plugin (carta_volume::plugin), the reference C++ host and the
# C++ tests. Cargo builds the Rust side; see docs/integrating-with-carta.md.
#
#   cmake -S . -B build && cmake --build build && ctest --test-dir build

# 3.16: Ubuntu 20.04's, the oldest system CARTA's packages are built on (nothing newer is used:
# no PROJECT_IS_TOP_LEVEL, string(JSON), file(REAL_PATH) or find_* REQUIRED).
cmake_minimum_required(VERSION 3.16)
project(carta_volume VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

# The host and the tests are built when this is the top-level project, not inside CARTA's.
set(carta_volume_top_level OFF)
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(carta_volume_top_level ON)
endif()
option(CARTA_VOLUME_BUILD_HOST "Build the reference C++ host (carta-volume-host)" ${carta_volume_top_level})
option(CARTA_VOLUME_BUILD_TESTS "Build the C++ tests and register them with CTest" ${carta_volume_top_level})
# Our C++ with every warning an error where this is the project being built (its CI); inside a
# host's build another compiler or flags may warn where ours do not, and that must not stop it.
option(CARTA_VOLUME_WERROR "Treat warnings in carta-volume's own C++ as errors" ${carta_volume_top_level})
if(CARTA_VOLUME_WERROR)
  set(CARTA_VOLUME_WARNINGS -Wall -Wextra -Werror)
else()
  set(CARTA_VOLUME_WARNINGS -Wall -Wextra)
endif()
# Inside a host's build (CARTA's add_subdirectory) the plugin is a static archive linked into
# the host: the host's `make install` installs none of it unless asked.
option(CARTA_VOLUME_INSTALL "Install the plugin's archive, headers and CMake package" ${carta_volume_top_level})

if(CARTA_VOLUME_BUILD_TESTS)
  # The conformance suite runs against both hosts: cargo builds the Rust host and the suite in
  # the same call as the plugin.
  set(CARTA_VOLUME_CARGO_PACKAGES carta-volume-cli carta-volume-conformance)
  set(CARTA_VOLUME_BUILD_HOST ON)
endif()

include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/CartaVolumePlugin.cmake)

if(CARTA_VOLUME_BUILD_HOST)
  include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/UWebSockets.cmake)
  add_subdirectory(cpp)
endif()

if(CARTA_VOLUME_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(CARTA_VOLUME_INSTALL)
  include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/Install.cmake)
endif()
