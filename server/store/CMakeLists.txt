# wikaf_store: the Storage interface and its two backends, SQLite (sqlite_storage.cpp, the only SQLite
# user) and PostgreSQL (postgres_storage.cpp, the only libpq user), with the schema's migrations
# (schema/migrations/{sqlite,postgresql}/NNNN_*.sql) embedded into the binary at build time; the
# stored texts' compression (text_compression.cpp, the only zstd user) with its dictionaries
# (schema/dictionaries/NNNN_KIND.zdict), embedded the same way.
find_package(SQLite3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(WIKAF_ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(WIKAF_LIBPQ REQUIRED IMPORTED_TARGET libpq)
file(GLOB WIKAF_MIGRATIONS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/schema/migrations/*/*.sql)
set(WIKAF_MIGRATIONS_CPP ${CMAKE_CURRENT_BINARY_DIR}/generated/embedded_migrations.cpp)
add_custom_command(
  OUTPUT ${WIKAF_MIGRATIONS_CPP}
  COMMAND ${CMAKE_COMMAND} -DMIGRATIONS_DIR=${PROJECT_SOURCE_DIR}/schema/migrations -DOUTPUT=${WIKAF_MIGRATIONS_CPP}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_migrations.cmake
  DEPENDS ${WIKAF_MIGRATIONS} ${CMAKE_CURRENT_SOURCE_DIR}/embed_migrations.cmake
          ${CMAKE_CURRENT_SOURCE_DIR}/write_if_changed.cmake
  COMMENT "Embedding schema migrations")
file(GLOB WIKAF_DICTIONARIES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/schema/dictionaries/*.zdict)
set(WIKAF_DICTIONARIES_CPP ${CMAKE_CURRENT_BINARY_DIR}/generated/embedded_dictionaries.cpp)
add_custom_command(
  OUTPUT ${WIKAF_DICTIONARIES_CPP}
  COMMAND ${CMAKE_COMMAND} -DDICTIONARIES_DIR=${PROJECT_SOURCE_DIR}/schema/dictionaries
          -DOUTPUT=${WIKAF_DICTIONARIES_CPP} -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_dictionaries.cmake
  DEPENDS ${WIKAF_DICTIONARIES} ${CMAKE_CURRENT_SOURCE_DIR}/embed_dictionaries.cmake
          ${CMAKE_CURRENT_SOURCE_DIR}/write_if_changed.cmake
  COMMENT "Embedding the stored texts' compression dictionaries")
add_library(wikaf_store STATIC storage_common.cpp sqlite_storage.cpp postgres_storage.cpp text_compression.cpp ${WIKAF_MIGRATIONS_CPP} ${WIKAF_DICTIONARIES_CPP})
target_link_libraries(wikaf_store PUBLIC wikaf_obs PRIVATE SQLite::SQLite3 PkgConfig::WIKAF_ZSTD PkgConfig::WIKAF_LIBPQ)
