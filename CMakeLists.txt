# carta-volume for C++ hosts: the plugin (carta_volume::plugin), the reference C++ host and the
# C++ tests. Cargo builds the Rust side; see docs/integrating-with-carta.md.
#
#   cmake -S . -B build && cmake --build build && ctest --test-dir build

cmake_minimum_required(VERSION 3.21)
project(carta_volume VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

option(CARTA_VOLUME_BUILD_HOST "Build the reference C++ host (carta-volume-host)" ${PROJECT_IS_TOP_LEVEL})
option(CARTA_VOLUME_BUILD_TESTS "Build the C++ tests and register them with CTest" ${PROJECT_IS_TOP_LEVEL})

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

include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/Install.cmake)
