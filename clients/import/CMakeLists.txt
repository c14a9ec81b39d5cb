# wikaf_import: GetSensorData log parser, phone adapter (raw phone sensors -> engine epochs),
# IPIN competition scoring and baselines, HTML report. Used by the wikaf CLI.
file(GLOB WIKAF_IMPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(wikaf_import STATIC ${WIKAF_IMPORT_SOURCES})
target_include_directories(wikaf_import PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(wikaf_import PUBLIC wikaf_engine)
