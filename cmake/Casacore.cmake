# casacore, which the CARTA-shaped test host reads images with as CARTA's loaders do (CASA
# images, MIRIAD, FITS). Only that host and its tests use it, never the plugin. Debian's
# casacore-dev has no CMake or pkg-config file, so the headers and libraries are found by name.
find_path(CASACORE_INCLUDE_DIR casacore/images/Images/ImageOpener.h)
set(CASACORE_LIBRARIES "")
foreach(component images coordinates lattices fits measures tables scimath scimath_f mirlib casa)
  find_library(CASACORE_${component}_LIBRARY casa_${component})
  if(NOT CASACORE_${component}_LIBRARY)
    set(CASACORE_INCLUDE_DIR CASACORE_INCLUDE_DIR-NOTFOUND)
  endif()
  list(APPEND CASACORE_LIBRARIES ${CASACORE_${component}_LIBRARY})
endforeach()
if(NOT CASACORE_INCLUDE_DIR)
  message(FATAL_ERROR "casacore not found: the CARTA-shaped test host reads images with it "
                      "(Debian: apt install casacore-dev; scripts/install-deps does). "
                      "-DCARTA_VOLUME_BUILD_TESTS=OFF builds without it.")
endif()
add_library(carta_volume_casacore INTERFACE)
target_include_directories(carta_volume_casacore SYSTEM INTERFACE ${CASACORE_INCLUDE_DIR} ${CASACORE_INCLUDE_DIR}/casacore)
target_link_libraries(carta_volume_casacore INTERFACE ${CASACORE_LIBRARIES})
