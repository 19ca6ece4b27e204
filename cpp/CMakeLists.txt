add_executable(carta-volume-host host/main.cc)
target_link_libraries(carta-volume-host PRIVATE carta_volume::plugin uwebsockets::uwebsockets)
target_compile_options(carta-volume-host PRIVATE -Wall -Wextra)

# The seam a CARTA-like SessionManager adds (examples/volume_seam.h), inside a host that behaves
# like CARTA's backend; CTest certifies it with the conformance suite.
add_executable(carta-shaped-host examples/carta_shaped_host.cc)
target_link_libraries(carta-shaped-host PRIVATE carta_volume::plugin uwebsockets::uwebsockets)
target_compile_options(carta-shaped-host PRIVATE -Wall -Wextra)
