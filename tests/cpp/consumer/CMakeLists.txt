# A host project that finds the installed plugin with find_package, as a CARTA build would.
cmake_minimum_required(VERSION 3.21)
project(carta_volume_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(carta_volume REQUIRED)
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE carta_volume::plugin)
