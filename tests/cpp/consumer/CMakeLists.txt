# A host project that finds the installed plugin with find_package, as a CARTA build would.
cmake_minimum_required(VERSION 3.16)
project(carta_volume_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
# CARTA's project enables C too (the package then finds HDF5 with FindHDF5; without C, through
# pkg-config): the install test builds both ways.
option(CONSUMER_ENABLES_C "Enable C as well, as CARTA's project does" OFF)
if(CONSUMER_ENABLES_C)
  enable_language(C)
endif()
find_package(carta_volume REQUIRED)
add_executable(consumer main.cc)
# The plain signature, after an earlier plain call, as CARTA links carta_backend: the guide's
# line must work there (mixing in PRIVATE would be refused).
find_package(Threads REQUIRED)
target_link_libraries(consumer Threads::Threads)
target_link_libraries(consumer carta_volume::plugin)
