# Compiled through carta_volume::headers, so the host's C++ builds beside cargo's; the link
# waits for the plugin's archive (docs/integrating-with-carta.md shows CARTA the same two lines).
add_library(carta_volume_host_objects OBJECT host/main.cc)
target_link_libraries(carta_volume_host_objects PRIVATE carta_volume::headers uwebsockets::uwebsockets)
target_compile_options(carta_volume_host_objects PRIVATE ${CARTA_VOLUME_WARNINGS})
add_executable(carta-volume-host)
target_link_libraries(carta-volume-host PRIVATE carta_volume_host_objects carta_volume::plugin uwebsockets::uwebsockets)

# The seam a CARTA-like SessionManager adds (include/carta_volume/volume_seam.h), inside a host
# that behaves like CARTA's backend and opens images through casacore (IDIA HDF5 through libhdf5)
# as CARTA does; CTest
# certifies it with the conformance suite. A test host: built with the tests only.
if(CARTA_VOLUME_BUILD_TESTS)
  include(${CARTA_VOLUME_SOURCE_DIR}/cmake/Casacore.cmake)
  add_library(carta_shaped_host_objects OBJECT examples/carta_shaped_host.cc)
  target_link_libraries(carta_shaped_host_objects PRIVATE carta_volume::headers uwebsockets::uwebsockets carta_volume_casacore)
  target_include_directories(carta_shaped_host_objects SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS})
  target_compile_options(carta_shaped_host_objects PRIVATE ${CARTA_VOLUME_WARNINGS})
  add_executable(carta-shaped-host)
  target_link_libraries(carta-shaped-host PRIVATE carta_shaped_host_objects carta_volume::plugin uwebsockets::uwebsockets
                        carta_volume_casacore ${HDF5_C_LIBRARIES})
endif()
