find_package(nlohmann_json 3 REQUIRED)
file(GLOB WIKAF_SERVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM WIKAF_SERVER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp)
if(NOT TARGET wikaf_clips)
  list(REMOVE_ITEM WIKAF_SERVER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/rules_check.cpp)
endif()
# The service's migrations (schema/migrations/NNNN_*.sql), embedded into the binary at build time.
file(GLOB WIKAF_MIGRATIONS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/schema/migrations/*.sql)
set(WIKAF_MIGRATIONS_CPP ${CMAKE_CURRENT_BINARY_DIR}/generated/embedded_migrations.cpp)
add_custom_command(
  OUTPUT ${WIKAF_MIGRATIONS_CPP}
  COMMAND ${CMAKE_COMMAND} -DMIGRATIONS_DIR=${PROJECT_SOURCE_DIR}/schema/migrations -DOUTPUT=${WIKAF_MIGRATIONS_CPP}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_migrations.cmake
  DEPENDS ${WIKAF_MIGRATIONS} ${CMAKE_CURRENT_SOURCE_DIR}/embed_migrations.cmake
  COMMENT "Embedding schema migrations")
add_library(wikaf_app STATIC ${WIKAF_SERVER_SOURCES} ${WIKAF_MIGRATIONS_CPP})
target_link_libraries(wikaf_app PUBLIC wikaf_engine nlohmann_json::nlohmann_json)
# The service: SQLite (storage.cpp), cpp-httplib (http_server.cpp; Debian builds it as a shared
# library with these feature macros), Boost.Beast/Asio (ws_server.cpp), threads.
find_package(SQLite3 REQUIRED)
find_package(Threads REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS system)
find_package(PkgConfig REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
target_link_libraries(wikaf_app PRIVATE SQLite::SQLite3 PkgConfig::CPP_HTTPLIB Boost::system)
target_link_libraries(wikaf_app PUBLIC Threads::Threads)
if(TARGET wikaf_import)
  target_link_libraries(wikaf_app PUBLIC wikaf_import)
  target_compile_definitions(wikaf_app PUBLIC WIKAF_HAVE_IMPORT=1)
endif()
if(TARGET wikaf_clips)
  target_link_libraries(wikaf_app PUBLIC wikaf_clips)
  target_compile_definitions(wikaf_app PUBLIC WIKAF_HAVE_CLIPS=1)
endif()
target_compile_definitions(wikaf_app PUBLIC WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}"
                                             WIKAF_VERSION="${PROJECT_VERSION}"
                                             WIKAF_DEFAULT_SCENARIO="${PROJECT_SOURCE_DIR}/../shared/data/vienna-tg2/scenario.json")
add_executable(wikaf main.cpp)
target_link_libraries(wikaf PRIVATE wikaf_app)
install(TARGETS wikaf RUNTIME DESTINATION bin)
