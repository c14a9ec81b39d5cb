# engine: pure library (Eigen, GeographicLib, the standard library). No I/O, no threads, no JSON.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_library(GEOGRAPHICLIB_LIBRARY NAMES Geographic GeographicLib REQUIRED)
find_path(GEOGRAPHICLIB_INCLUDE_DIR GeographicLib/LocalCartesian.hpp REQUIRED)

file(GLOB WIKAF_ENGINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(wikaf_engine STATIC ${WIKAF_ENGINE_SOURCES})
target_include_directories(wikaf_engine PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(wikaf_engine PRIVATE ${GEOGRAPHICLIB_INCLUDE_DIR})
target_link_libraries(wikaf_engine PUBLIC Eigen3::Eigen PRIVATE ${GEOGRAPHICLIB_LIBRARY})

if(WIKAF_WITH_CLIPS AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/clips/CMakeLists.txt)
  add_subdirectory(clips)
endif()
