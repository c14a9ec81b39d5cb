cmake_minimum_required(VERSION 3.25)
project(wikaf VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(WIKAF_BUILD_TESTS "Build the test suite" ON)
option(WIKAF_WITH_CLIPS "Build the CLIPS knowledge-base prefilter" ON)
option(WIKAF_FUZZ "Build libFuzzer fuzz targets with ASan/UBSan (needs clang)" OFF)

add_compile_options(-Wall -Wextra -Wpedantic)
if(WIKAF_FUZZ)
  add_compile_options(-fsanitize=address,undefined,fuzzer-no-link -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# Where the built-in knowledge base lives when running from the build tree.
set(WIKAF_SOURCE_RULES_DIR "${CMAKE_CURRENT_SOURCE_DIR}/rules")

add_subdirectory(engine)
add_subdirectory(sim)
add_subdirectory(clients)
add_subdirectory(tools)
add_subdirectory(server)

if(WIKAF_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

install(DIRECTORY rules/ DESTINATION share/wikaf/rules)
