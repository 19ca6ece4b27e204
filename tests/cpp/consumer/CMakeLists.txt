# A host project that finds the installed plugin with find_package, as a CARTA build would.
cmake_minimum_required(VERSION 3.16)
project(carta_volume_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(carta_volume REQUIRED)
add_executable(consumer main.cc)
# The plain signature, after an earlier plain call, as CARTA links carta_backend: the guide's
# line must work there (mixing in PRIVATE would be refused).
find_package(Threads REQUIRED)
target_link_libraries(consumer Threads::Threads)
target_link_libraries(consumer carta_volume::plugin)
