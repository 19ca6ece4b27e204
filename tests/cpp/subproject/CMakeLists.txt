# A host project that builds the plugin with add_subdirectory, as CARTA's backend does: its own
# `cmake --install` must install none of the plugin (a static archive linked into the host)
# unless it asks with CARTA_VOLUME_INSTALL; its C++ must not wait for the plugin's Rust.
cmake_minimum_required(VERSION 3.16)
project(carta_volume_subproject LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 17)
add_subdirectory(${CARTA_VOLUME_DIR} carta-volume)
# Its sources compile through carta_volume::headers, beside the plugin's cargo build; only the
# link waits for the archive (CheckBuildOrder.cmake).
add_library(subproject_host_objects OBJECT ../consumer/main.cc)
target_link_libraries(subproject_host_objects carta_volume::headers)
add_executable(subproject_host)
target_link_libraries(subproject_host subproject_host_objects carta_volume::plugin)
install(TARGETS subproject_host)
