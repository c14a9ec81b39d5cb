# Tests: one GoogleTest executable per area, registered with CTest. Each area folder owns its
# CMakeLists.txt; an area is built when its folder has one.
find_package(GTest REQUIRED)
include(GoogleTest)
# The benchmarks and the soak client are programs, not tests: they are left out of the default
# build (the test command's), and scripts/bench.sh and scripts/soak.sh build them by name. Their
# three Beast load clients alone take about 250 CPU-seconds to compile, a tenth of the build.
# The tests' own code is compiled with -O1 and line tables only (-g1) in the test command's
# RelWithDebInfo build (the libraries under test keep -O2 -g): the test executables build in 5.9
# CPU-minutes against 9.3 with -O1 -g (test_rest_api.cpp 14 s against 22 s; 29 s at -O2 -g), a
# failing test's backtrace keeps its files and lines, and x86-64's SSE arithmetic gives the same
# results at every level. The benchmarks keep the build type's flags. (Precompiling the common
# headers, GoogleTest, nlohmann_json and Eigen, saved another 0.9 CPU-minutes, about 25 s of the
# test command: not worth a 200 MB header file and the GCC 12 -Warray-bounds false positives it
# brings out.)
get_directory_property(WIKAF_TEST_COMPILE_OPTIONS COMPILE_OPTIONS)
foreach(area layers engine clips clients server service contract bench fuzz dashboard phone soak cluster)
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    continue()
  endif()
  if(area STREQUAL "bench" OR area STREQUAL "soak")
    set_directory_properties(PROPERTIES COMPILE_OPTIONS "${WIKAF_TEST_COMPILE_OPTIONS}")
    add_subdirectory(${area} EXCLUDE_FROM_ALL)
  else()
    set_directory_properties(PROPERTIES COMPILE_OPTIONS
      "${WIKAF_TEST_COMPILE_OPTIONS};$<$<CONFIG:RelWithDebInfo>:-O1>;$<$<CONFIG:RelWithDebInfo>:-g1>")
    add_subdirectory(${area})
  endif()
endforeach()
set_directory_properties(PROPERTIES COMPILE_OPTIONS "${WIKAF_TEST_COMPILE_OPTIONS}")
