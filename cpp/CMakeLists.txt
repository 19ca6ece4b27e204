add_executable(carta-volume-host host/main.cc)
target_link_libraries(carta-volume-host PRIVATE carta_volume::plugin uwebsockets::uwebsockets)
target_compile_options(carta-volume-host PRIVATE -Wall -Wextra)

# The seam a CARTA-like SessionManager adds, compiled so that it stays true.
add_library(carta_volume_session_manager_example OBJECT examples/session_manager.cc)
target_link_libraries(carta_volume_session_manager_example PRIVATE carta_volume::plugin uwebsockets::uwebsockets)
target_compile_options(carta_volume_session_manager_example PRIVATE -Wall -Wextra)
