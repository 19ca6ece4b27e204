add_executable(carta-volume-host host/main.cc)
target_link_libraries(carta-volume-host PRIVATE carta_volume::plugin uwebsockets::uwebsockets)
target_compile_options(carta-volume-host PRIVATE -Wall -Wextra)

# The seam a CARTA-like SessionManager adds (include/carta_volume/volume_seam.h), inside a host
# that behaves like CARTA's backend and opens images through casacore as CARTA does; CTest
# certifies it with the conformance suite. A test host: built with the tests only.
if(CARTA_VOLUME_BUILD_TESTS)
  include(${CARTA_VOLUME_SOURCE_DIR}/cmake/Casacore.cmake)
  add_executable(carta-shaped-host examples/carta_shaped_host.cc)
  target_link_libraries(carta-shaped-host PRIVATE carta_volume::plugin uwebsockets::uwebsockets carta_volume_casacore)
  target_compile_options(carta-shaped-host PRIVATE -Wall -Wextra)
endif()
