# A host project that builds the plugin with add_subdirectory, as CARTA's backend does: its own
# `cmake --install` must install none of the plugin (a static archive linked into the host)
# unless it asks with CARTA_VOLUME_INSTALL.
cmake_minimum_required(VERSION 3.16)
project(carta_volume_subproject LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 17)
add_subdirectory(${CARTA_VOLUME_DIR} carta-volume)
add_executable(subproject_host ../consumer/main.cc)
target_link_libraries(subproject_host carta_volume::plugin)
install(TARGETS subproject_host)
