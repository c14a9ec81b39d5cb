# Tests: one GoogleTest executable per area, registered with CTest. Each area folder owns its
# CMakeLists.txt; an area is built when its folder has one.
find_package(GTest REQUIRED)
include(GoogleTest)
# The benchmarks and the soak client are programs, not tests: they are left out of the default
# build (the test command's), and scripts/bench.sh and scripts/soak.sh build them by name. Their
# three Beast load clients alone take about 250 CPU-seconds to compile, a tenth of the build.
# The tests' own code is compiled with -O1 in the test command's RelWithDebInfo build (the libraries
# under test keep -O2): it compiles in two thirds of the time (test_rest_api.cpp: 18 s against 29 s)
# and x86-64's SSE arithmetic gives the same results at every level. The benchmarks keep the
# build type's flags.
get_directory_property(WIKAF_TEST_COMPILE_OPTIONS COMPILE_OPTIONS)
foreach(area layers engine clips clients server service contract bench fuzz dashboard phone soak cluster)
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    continue()
  endif()
  if(area STREQUAL "bench" OR area STREQUAL "soak")
    set_directory_properties(PROPERTIES COMPILE_OPTIONS "${WIKAF_TEST_COMPILE_OPTIONS}")
    add_subdirectory(${area} EXCLUDE_FROM_ALL)
  else()
    set_directory_properties(PROPERTIES COMPILE_OPTIONS "${WIKAF_TEST_COMPILE_OPTIONS};$<$<CONFIG:RelWithDebInfo>:-O1>")
    add_subdirectory(${area})
  endif()
endforeach()
set_directory_properties(PROPERTIES COMPILE_OPTIONS "${WIKAF_TEST_COMPILE_OPTIONS}")
