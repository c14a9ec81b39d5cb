# wikaf_clips: the CLIPS knowledge-base prefilter (the only code that includes clips.h).
# Debian's libclips-dev 6.30 ships a static library and headers, no pkg-config file.
find_path(CLIPS_INCLUDE_DIR clips/clips.h REQUIRED)
find_library(CLIPS_LIBRARY NAMES libclips.a clips REQUIRED)
find_library(MATH_LIBRARY m)  # libclips.a uses sqrt, pow, exp, log, sin, cos, floor

file(GLOB WIKAF_CLIPS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(wikaf_clips STATIC ${WIKAF_CLIPS_SOURCES})
# SYSTEM: the CLIPS headers are not warning-clean under -Wall -Wextra -Wpedantic.
target_include_directories(wikaf_clips SYSTEM PRIVATE ${CLIPS_INCLUDE_DIR})
target_link_libraries(wikaf_clips PUBLIC wikaf_engine PRIVATE ${CLIPS_LIBRARY})
if(MATH_LIBRARY)
  target_link_libraries(wikaf_clips PRIVATE ${MATH_LIBRARY})
endif()
# The sandbox's hard memory ceiling (clips_sandbox.cpp) sees each of CLIPS's allocations first.
target_link_options(wikaf_clips INTERFACE "LINKER:--wrap=genalloc,--wrap=genrealloc,--wrap=gm1,--wrap=gm2,--wrap=gm3")
# The bridge (clips_prefilter.cpp) skips CLIPS's fact hash table, which only finds duplicate facts.
target_link_options(wikaf_clips INTERFACE
                    "LINKER:--wrap=HandleFactDuplication,--wrap=AddHashedFact,--wrap=RemoveHashedFact")
