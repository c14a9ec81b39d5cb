# Tests: one GoogleTest executable per area, registered with CTest. Each area folder owns its
# CMakeLists.txt; an area is built when its folder has one.
find_package(GTest REQUIRED)
include(GoogleTest)
# The benchmarks and the soak client are programs, not tests: they are left out of the default
# build (the test command's), and scripts/bench.sh and scripts/soak.sh build them by name. Their
# three Beast load clients alone take about 250 CPU-seconds to compile, a tenth of the build.
foreach(area layers engine clips clients server service contract bench fuzz dashboard phone soak cluster)
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    continue()
  endif()
  if(area STREQUAL "bench" OR area STREQUAL "soak")
    add_subdirectory(${area} EXCLUDE_FROM_ALL)
  else()
    add_subdirectory(${area})
  endif()
endforeach()
