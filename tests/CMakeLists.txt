# CTest: the bridge's C++ unit tests, the proof that the plugin coexists with a host's own
# libzfp and libhdf5, and the conformance suite against both hosts.

# Config mode: GoogleTest's own package defines GTest::gtest on every CMake (FindGTest only from 3.20).
find_package(GTest CONFIG REQUIRED)
find_library(CARTA_VOLUME_SYSTEM_ZFP zfp)
find_path(CARTA_VOLUME_SYSTEM_ZFP_INCLUDE zfp.h)
if(NOT CARTA_VOLUME_SYSTEM_ZFP OR NOT CARTA_VOLUME_SYSTEM_ZFP_INCLUDE)
  message(FATAL_ERROR "the coexistence test needs the system libzfp (Debian: libzfp-dev)")
endif()

set(conformance "${CARTA_VOLUME_CARGO_OUTPUT_DIR}/cvol-conformance")
set(cvol "${CARTA_VOLUME_CARGO_OUTPUT_DIR}/cvol")
set(test_data "${CMAKE_CURRENT_BINARY_DIR}/data")

# The cubes the C++ tests serve: the conformance suite's fixture folder.
add_test(NAME prepare_test_data COMMAND ${conformance} prepare ${test_data})
set_tests_properties(prepare_test_data PROPERTIES FIXTURES_SETUP test_data)

add_executable(bridge_test cpp/bridge_test.cc)
target_link_libraries(bridge_test PRIVATE carta_volume::plugin GTest::gtest GTest::gtest_main)
target_compile_options(bridge_test PRIVATE ${CARTA_VOLUME_WARNINGS})
add_test(NAME bridge_test COMMAND bridge_test)
set_tests_properties(bridge_test PROPERTIES
  FIXTURES_REQUIRED test_data ENVIRONMENT "CARTA_VOLUME_TEST_DATA=${test_data}" TIMEOUT 300)

# An image a C++ host opened, served by its file id from the host's reads.
add_executable(host_image_test cpp/host_image_test.cc)
target_link_libraries(host_image_test PRIVATE carta_volume::plugin GTest::gtest GTest::gtest_main)
target_compile_options(host_image_test PRIVATE ${CARTA_VOLUME_WARNINGS})
add_test(NAME host_image_test COMMAND host_image_test)
set_tests_properties(host_image_test PROPERTIES
  FIXTURES_REQUIRED test_data ENVIRONMENT "CARTA_VOLUME_TEST_DATA=${test_data}" TIMEOUT 300)

# A host that links the system libzfp and libhdf5 itself, and the plugin.
add_executable(coexistence_test cpp/coexistence_test.cc)
target_include_directories(coexistence_test PRIVATE ${CARTA_VOLUME_SYSTEM_ZFP_INCLUDE} ${HDF5_C_INCLUDE_DIRS})
target_link_libraries(coexistence_test PRIVATE
  ${CARTA_VOLUME_SYSTEM_ZFP} ${HDF5_C_LIBRARIES} carta_volume::plugin GTest::gtest GTest::gtest_main ${CMAKE_DL_LIBS})
target_compile_options(coexistence_test PRIVATE ${CARTA_VOLUME_WARNINGS})
add_test(NAME coexistence_test COMMAND coexistence_test)
set_tests_properties(coexistence_test PROPERTIES
  FIXTURES_REQUIRED test_data ENVIRONMENT "CARTA_VOLUME_TEST_DATA=${test_data}" TIMEOUT 300)

# A host's logger gets the plugin's log (its own process: logging is set up once per process).
add_executable(log_sink_test cpp/log_sink_test.cc)
target_link_libraries(log_sink_test PRIVATE carta_volume::plugin GTest::gtest GTest::gtest_main)
target_compile_options(log_sink_test PRIVATE ${CARTA_VOLUME_WARNINGS})
add_test(NAME log_sink_test COMMAND log_sink_test)
set_tests_properties(log_sink_test PROPERTIES
  FIXTURES_REQUIRED test_data ENVIRONMENT "CARTA_VOLUME_TEST_DATA=${test_data}" TIMEOUT 300)

# The shipped spdlog sink, as CARTA installs it (spdlog is the test's, never the plugin's).
find_package(spdlog CONFIG REQUIRED)
add_executable(spdlog_sink_test cpp/spdlog_sink_test.cc)
target_link_libraries(spdlog_sink_test PRIVATE carta_volume::plugin spdlog::spdlog GTest::gtest GTest::gtest_main)
target_compile_options(spdlog_sink_test PRIVATE ${CARTA_VOLUME_WARNINGS})
add_test(NAME spdlog_sink_test COMMAND spdlog_sink_test)
set_tests_properties(spdlog_sink_test PROPERTIES
  FIXTURES_REQUIRED test_data ENVIRONMENT "CARTA_VOLUME_TEST_DATA=${test_data}" TIMEOUT 300)

# The seam CARTA adds, on a loop the test runs by hand: nothing sent after a close, the loop's
# end or the seam's destruction; images registered from worker threads while the socket closes.
add_executable(volume_seam_test cpp/volume_seam_test.cc)
target_link_libraries(volume_seam_test PRIVATE carta_volume::plugin uwebsockets::uwebsockets GTest::gtest GTest::gtest_main)
target_compile_options(volume_seam_test PRIVATE ${CARTA_VOLUME_WARNINGS})
add_test(NAME volume_seam_test COMMAND volume_seam_test)
set_tests_properties(volume_seam_test PROPERTIES
  FIXTURES_REQUIRED test_data ENVIRONMENT "CARTA_VOLUME_TEST_DATA=${test_data}" TIMEOUT 300)

# A host's own libm calls stay with libm (the archive's compiler-builtins copies are hidden).
add_executable(libm_test cpp/libm_test.cc)
set_target_properties(libm_test PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_link_libraries(libm_test PRIVATE carta_volume::plugin GTest::gtest GTest::gtest_main m ${CMAKE_DL_LIBS})
target_compile_options(libm_test PRIVATE ${CARTA_VOLUME_WARNINGS} -fno-builtin)
add_test(NAME libm_calls_stay_with_libm COMMAND libm_test)

# The archive exports the plugin's API and nothing of ZFP, HDF5 or Rust's internals.
add_test(NAME plugin_exports_only_its_api
  COMMAND ${CMAKE_COMMAND} -DARCHIVE=${CARTA_VOLUME_PLUGIN_ARCHIVE}
          -DNM=${CARTA_VOLUME_NM} -P ${CMAKE_CURRENT_SOURCE_DIR}/cpp/CheckExports.cmake)

# The conformance suite, one CTest per check (`ctest -R conformance_cpp_host.image`), against
# the reference C++ host, `cvol serve`, and the seam of carta_volume/volume_seam.h inside a
# host shaped like CARTA's backend: silent until asked, binary frames its own, an auth token in
# the URL, exit(0) from its signal handler. Each test starts its host, runs its check and stops
# the host (with work under way for stop-while-busy).
set(conformance_checks
  file-list file-select coarsest-volume cropped-volume budget-and-ids image burst fair-frames
  closed-frame progressive frame-budget bad-input sources-and-movie
  concurrent disconnect deflate vanishing-clients slow-reader changing-file short-soak
  stop-while-busy)
set(carta_shaped_traits --silent-on-connect --host-owns-binary --token conformance-token)
foreach(check IN LISTS conformance_checks ITEMS token)
  if(NOT check STREQUAL "token")
    add_test(NAME conformance_cpp_host.${check}
      COMMAND ${conformance} --only ${check} host $<TARGET_FILE:carta-volume-host> --threads 2)
    add_test(NAME conformance_rust_host.${check}
      COMMAND ${conformance} --only ${check} host ${cvol} serve --threads 2)
    set_tests_properties(conformance_cpp_host.${check} conformance_rust_host.${check}
      PROPERTIES TIMEOUT 300)
  endif()
  add_test(NAME conformance_carta_shaped_host.${check}
    COMMAND ${conformance} ${carta_shaped_traits} --only ${check}
            host $<TARGET_FILE:carta-shaped-host> --threads 2 --token conformance-token)
  set_tests_properties(conformance_carta_shaped_host.${check} PROPERTIES TIMEOUT 300)
endforeach()
# CARTA's second exit path: no session for --exit-timeout seconds after the last one closed
# with work under way, SIGALRM; the host must exit by itself with status 0.
add_test(NAME conformance_carta_shaped_host.exit-when-idle
  COMMAND ${conformance} ${carta_shaped_traits} --exits-when-idle 2 --only file-list
          host $<TARGET_FILE:carta-shaped-host> --threads 2 --token conformance-token --exit-timeout 2)
set_tests_properties(conformance_carta_shaped_host.exit-when-idle PROPERTIES TIMEOUT 300)
# CARTA's OPEN_FILE and CLOSE_FILE: a CASA image (written by python3-casacore from the fixture's
# FITS file) and a FITS file opened through casacore in the host, served by file id.
add_test(NAME conformance_carta_shaped_host.open-file
  COMMAND ${conformance} ${carta_shaped_traits} --opens-files --only open-file
          host $<TARGET_FILE:carta-shaped-host> --threads 2 --token conformance-token)
# A CARTA-shaped frontend page in Chromium on the same host: one socket, OPEN_FILE, the 3-D view.
add_test(NAME conformance_carta_shaped_host.carta-page
  COMMAND ${conformance} ${carta_shaped_traits} --opens-files --only carta-page
          host $<TARGET_FILE:carta-shaped-host> --threads 2 --token conformance-token)
# The widget in CARTA's stack: the client packed by npm, a React 17 / MobX 6 / webpack 5 app
# (tests/carta-app, its packages from the npm registry at its lock file's versions) on the host.
add_test(NAME conformance_carta_shaped_host.carta-widget
  COMMAND ${conformance} ${carta_shaped_traits} --opens-files --only carta-widget
          host $<TARGET_FILE:carta-shaped-host> --threads 2 --token conformance-token)
# CARTA's --idle_timeout: a client that only sends the plugin's requests is active.
add_test(NAME conformance_carta_shaped_host.idle-timeout
  COMMAND ${conformance} ${carta_shaped_traits} --idle-timeout 3 --only idle-timeout
          host $<TARGET_FILE:carta-shaped-host> --threads 2 --token conformance-token --idle-timeout 3)
set_tests_properties(conformance_carta_shaped_host.open-file conformance_carta_shaped_host.carta-page
  conformance_carta_shaped_host.carta-widget conformance_carta_shaped_host.idle-timeout
  PROPERTIES TIMEOUT 300)
# Big FITS cubes opened quickly: both hosts started so that every FITS file counts as big, and
# with no cache folder (each run starts cold).
add_test(NAME conformance_cpp_host.quick-open
  COMMAND ${conformance} --quick-open --only quick-open
          host $<TARGET_FILE:carta-volume-host> --threads 2 --estimate-above 0)
add_test(NAME conformance_rust_host.quick-open
  COMMAND ${conformance} --quick-open --only quick-open
          host ${cvol} serve --threads 2 --estimate-above-mib 0 --cache-dir none)
set_tests_properties(conformance_cpp_host.quick-open conformance_rust_host.quick-open
  PROPERTIES TIMEOUT 300)
# Every check the suite has is registered above.
add_test(NAME conformance_checks_are_all_registered
  COMMAND ${CMAKE_COMMAND} "-DCONFORMANCE=${conformance}" "-DEXPECTED=${conformance_checks}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cpp/CheckConformanceList.cmake)

# A host that adds the plugin with add_subdirectory (CARTA) installs none of it unless asked.
add_test(NAME subproject_installs_none_of_the_plugin
  COMMAND ${CMAKE_COMMAND} -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}/cpp/subproject
          -DBINARY=${CMAKE_CURRENT_BINARY_DIR}/subproject-test -DCARTA_VOLUME_DIR=${PROJECT_SOURCE_DIR}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cpp/CheckSubprojectInstall.cmake)
set_tests_properties(subproject_installs_none_of_the_plugin PROPERTIES TIMEOUT 300)

# The same host's sources wait for the bridge's header only, not for the plugin's Rust.
add_test(NAME host_sources_compile_beside_the_rust_build
  COMMAND ${CMAKE_COMMAND} -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}/cpp/subproject
          -DBINARY=${CMAKE_CURRENT_BINARY_DIR}/build-order-test -DCARTA_VOLUME_DIR=${PROJECT_SOURCE_DIR}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cpp/CheckBuildOrder.cmake)
# The header the tool writes is the one cxx-build compiled the archive's glue against.
add_test(NAME bridge_header_is_cxx_builds
  COMMAND ${CMAKE_COMMAND} -E compare_files
          ${CARTA_VOLUME_GENERATED_INCLUDE}/carta-volume-bridge/src/lib.rs.h
          ${CARTA_VOLUME_CARGO_TARGET_DIR}/cxxbridge/carta-volume-bridge/src/lib.rs.h)
add_test(NAME cxx_header_is_cxx_builds
  COMMAND ${CMAKE_COMMAND} -E compare_files
          ${CARTA_VOLUME_GENERATED_INCLUDE}/rust/cxx.h ${CARTA_VOLUME_CARGO_TARGET_DIR}/cxxbridge/rust/cxx.h)
set_tests_properties(host_sources_compile_beside_the_rust_build PROPERTIES TIMEOUT 300)

# cmake --install, then find_package(carta_volume) from another project.
add_test(NAME install_and_find_package
  COMMAND ${CMAKE_COMMAND} -DBUILD=${PROJECT_BINARY_DIR} -DWORK=${CMAKE_CURRENT_BINARY_DIR}/install-test
          -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}/cpp/consumer -DDATA=${test_data}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cpp/InstallAndConsume.cmake)
set_tests_properties(install_and_find_package PROPERTIES FIXTURES_REQUIRED test_data TIMEOUT 600)

# CTest starts the tests of highest COST first (a clean build has no timings of earlier runs):
# the longest ones, so that none of them starts last and runs alone (`ctest --parallel`).
set_tests_properties(conformance_carta_shaped_host.carta-widget PROPERTIES COST 40)
set_tests_properties(conformance_carta_shaped_host.carta-page PROPERTIES COST 30)
set_tests_properties(conformance_carta_shaped_host.idle-timeout PROPERTIES COST 12)
set_tests_properties(install_and_find_package PROPERTIES COST 10)
set_tests_properties(conformance_cpp_host.slow-reader conformance_rust_host.slow-reader
  conformance_carta_shaped_host.slow-reader PROPERTIES COST 8)
