# uWebSockets and uSockets for the C++ host, from the source cargo fetched with the
# `libuwebsockets-sys` package (the same source the Rust host builds), so nothing of it is
# committed. Defines uwebsockets::uwebsockets: plain TCP (LIBUS_NO_SSL), epoll, zlib for
# permessage-deflate.

include_guard(GLOBAL)

if(NOT UWEBSOCKETS_SOURCE_DIR)
  # Every platform's packages: the sources the build compiles itself (uWebSockets here, libzfp
  # and SZ3 in the codec) are dependencies for no platform, which a fetch for this machine's
  # target alone would leave out.
  execute_process(
    COMMAND ${CARGO_EXECUTABLE} fetch --locked ${CARTA_VOLUME_CARGO_OFFLINE} ${CARTA_VOLUME_CARGO_SOURCES}
            --manifest-path ${CARTA_VOLUME_SOURCE_DIR}/Cargo.toml
    RESULT_VARIABLE fetch_result)
  if(NOT fetch_result EQUAL 0)
    message(FATAL_ERROR "cargo fetch failed; set UWEBSOCKETS_SOURCE_DIR to uWebSockets' source instead")
  endif()
  execute_process(
    COMMAND ${CARGO_EXECUTABLE} metadata --format-version 1 --offline --locked ${CARTA_VOLUME_CARGO_SOURCES}
            --manifest-path ${CARTA_VOLUME_SOURCE_DIR}/crates/uwebsockets-sys/Cargo.toml
    OUTPUT_VARIABLE metadata
    RESULT_VARIABLE metadata_result)
  if(NOT metadata_result EQUAL 0)
    message(FATAL_ERROR "cargo metadata failed; set UWEBSOCKETS_SOURCE_DIR to uWebSockets' source instead")
  endif()
  # The registry package's manifest path (string(JSON) would need CMake 3.19).
  string(REGEX MATCH "\"manifest_path\":\"([^\"]*/libuwebsockets-sys-[0-9][^\"/]*)/Cargo.toml\""
         _ "${metadata}")
  if(CMAKE_MATCH_1)
    set(UWEBSOCKETS_SOURCE_DIR "${CMAKE_MATCH_1}/uWebSockets" CACHE PATH "uWebSockets' source")
  endif()
endif()
if(NOT EXISTS "${UWEBSOCKETS_SOURCE_DIR}/uSockets/src/libusockets.h")
  message(FATAL_ERROR "no uWebSockets source found (UWEBSOCKETS_SOURCE_DIR='${UWEBSOCKETS_SOURCE_DIR}')")
endif()
message(STATUS "uWebSockets source: ${UWEBSOCKETS_SOURCE_DIR}")

find_package(ZLIB REQUIRED)
find_package(Threads REQUIRED)

set(usockets_dir "${UWEBSOCKETS_SOURCE_DIR}/uSockets/src")
add_library(carta_volume_usockets STATIC
  ${usockets_dir}/bsd.c ${usockets_dir}/context.c ${usockets_dir}/loop.c
  ${usockets_dir}/socket.c ${usockets_dir}/udp.c ${usockets_dir}/eventing/epoll_kqueue.c)
target_include_directories(carta_volume_usockets PUBLIC ${usockets_dir})
target_compile_definitions(carta_volume_usockets PUBLIC LIBUS_NO_SSL)
set_target_properties(carta_volume_usockets PROPERTIES C_STANDARD 11 POSITION_INDEPENDENT_CODE ON)
# Third-party code: its warnings are not ours to fix.
target_compile_options(carta_volume_usockets PRIVATE -w)

add_library(carta_volume_uwebsockets INTERFACE)
target_include_directories(carta_volume_uwebsockets SYSTEM INTERFACE ${UWEBSOCKETS_SOURCE_DIR}/src)
target_link_libraries(carta_volume_uwebsockets INTERFACE carta_volume_usockets ZLIB::ZLIB Threads::Threads)
add_library(uwebsockets::uwebsockets ALIAS carta_volume_uwebsockets)
