# Fails when the conformance suite has a check that tests/CMakeLists.txt does not register
# (or registers one it no longer has).
# cmake -DCONFORMANCE=cvol-conformance -DEXPECTED="a;b;…" -P CheckConformanceList.cmake
execute_process(COMMAND ${CONFORMANCE} list OUTPUT_VARIABLE listed RESULT_VARIABLE result)
if(NOT result EQUAL 0)
  message(FATAL_ERROR "${CONFORMANCE} list failed")
endif()
string(STRIP "${listed}" listed)
string(REPLACE "\n" ";" listed "${listed}")
if(NOT listed STREQUAL EXPECTED)
  message(FATAL_ERROR "the suite's checks (${listed}) are not the ones CTest registers (${EXPECTED})")
endif()
