#pragma once
// The PostgreSQL of the tests: the server that the ctest fixture started (its URL, or the reason it
// did not start, in the file named by WIKAF_TEST_PG_URL_FILE), and a fresh database per test,
// created with psql. The service tests run against it when WIKAF_TEST_DB=postgresql (test_config).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <string>

namespace wikaf::app {

/// The fixture server's URL (postgresql://wikaf:...@127.0.0.1:PORT/wikaf), or "" with error.
inline std::string test_pg_base_url(std::string& error) {
  const char* file = std::getenv("WIKAF_TEST_PG_URL_FILE");
  if (!file || !*file) {
    error = "WIKAF_TEST_PG_URL_FILE is not set: run the PostgreSQL cases through ctest (fixture wikaf_pg)";
    return "";
  }
  std::ifstream in(file);
  std::string url;
  std::getline(in, url);
  if (url.rfind("postgresql://", 0) != 0) {
    error = url.empty() ? std::string("no PostgreSQL URL in ") + file : url;
    return "";
  }
  return url;
}

/// Runs one SQL command through psql on the URL; "" or the error.
inline std::string test_psql(const std::string& url, const std::string& sql) {
  const std::string command = "psql -qAtX '" + url + "' -c \"" + sql + "\" 2>&1";
  FILE* p = ::popen(command.c_str(), "r");
  if (!p) return "cannot run psql";
  std::string out;
  char buf[256];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  const int rc = ::pclose(p);
  return rc == 0 ? "" : "psql: " + out;
}

/// A fresh, empty database on the fixture server, the same one for the same name within this
/// process; its URL, or "" with error.
inline std::string test_pg_database(const std::string& name, std::string& error) {
  static std::mutex mutex;
  static std::map<std::string, std::string> made;
  std::lock_guard lock(mutex);
  if (auto it = made.find(name); it != made.end()) return it->second;
  const std::string base = test_pg_base_url(error);
  if (base.empty()) return "";
  static int counter = 0;
  const std::string db = "t" + std::to_string(::getpid()) + "_" + std::to_string(++counter);
  if (std::string e = test_psql(base, "CREATE DATABASE " + db); !e.empty()) {
    error = "CREATE DATABASE " + db + ": " + e;
    return "";
  }
  const std::string url = base.substr(0, base.rfind('/') + 1) + db;
  made[name] = url;
  return url;
}

/// The database a service test uses in place of the SQLite file sqlite_path: the file itself, or
/// with WIKAF_TEST_DB=postgresql a fresh PostgreSQL database (the same one for the same path, so
/// that a test that restarts its service finds its data); a failure when there is none.
inline std::string test_db_file(const std::string& sqlite_path) {
  const char* db = std::getenv("WIKAF_TEST_DB");
  if (!db || std::string(db) != "postgresql") return sqlite_path;
  std::string error;
  const std::string url = test_pg_database(sqlite_path, error);
  if (url.empty()) ADD_FAILURE() << "WIKAF_TEST_DB=postgresql: " << error;
  return url;
}

}  // namespace wikaf::app
