#include "server/log.hpp"

#include <atomic>
#include <cstdio>
#include <mutex>

namespace wikaf::app {
namespace {
std::atomic<int> g_min_level{1};
std::mutex g_mutex;
int level_rank(const std::string& l) {
  if (l == "debug") return 0;
  if (l == "info") return 1;
  if (l == "warn") return 2;
  return 3;
}
}  // namespace

void set_log_level(const std::string& level) { g_min_level = level_rank(level); }

void log_event(const std::string& level, const std::string& event, const std::vector<LogField>& fields) {
  if (level_rank(level) < g_min_level) return;
  const std::string line = encode_log_line(level, event, fields) + "\n";
  std::lock_guard lock(g_mutex);
  std::fwrite(line.data(), 1, line.size(), stderr);
  std::fflush(stderr);
}

}  // namespace wikaf::app
