# wikaf_store: the Storage interface and its SQLite backend (the only SQLite user), with the
# schema's migrations (schema/migrations/NNNN_*.sql) embedded into the binary at build time.
find_package(SQLite3 REQUIRED)
file(GLOB WIKAF_MIGRATIONS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/schema/migrations/*.sql)
set(WIKAF_MIGRATIONS_CPP ${CMAKE_CURRENT_BINARY_DIR}/generated/embedded_migrations.cpp)
add_custom_command(
  OUTPUT ${WIKAF_MIGRATIONS_CPP}
  COMMAND ${CMAKE_COMMAND} -DMIGRATIONS_DIR=${PROJECT_SOURCE_DIR}/schema/migrations -DOUTPUT=${WIKAF_MIGRATIONS_CPP}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_migrations.cmake
  DEPENDS ${WIKAF_MIGRATIONS} ${CMAKE_CURRENT_SOURCE_DIR}/embed_migrations.cmake
  COMMENT "Embedding schema migrations")
add_library(wikaf_store STATIC storage.cpp ${WIKAF_MIGRATIONS_CPP})
target_link_libraries(wikaf_store PUBLIC wikaf_obs PRIVATE SQLite::SQLite3)
