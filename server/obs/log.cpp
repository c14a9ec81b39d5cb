#include "server/obs/log.hpp"

#include <atomic>
#include <cmath>
#include <cstdio>
#include <mutex>

#include <nlohmann/json.hpp>

#include "server/obs/clock.hpp"

namespace wikaf::app {

std::string encode_log_line(const std::string& level, const std::string& event, const std::vector<LogField>& fields) {
  const double now = unix_now_s();
  using json = nlohmann::json;
  json j = {{"ts", iso_time(now)}, {"level", level}, {"event", event}};
  for (const LogField& f : fields) {
    if (f.is_json)
      j[f.key] = json::parse(f.text, nullptr, false);
    else if (f.is_number && std::floor(f.number) == f.number && std::fabs(f.number) < 9e15)
      j[f.key] = static_cast<long long>(f.number);
    else
      j[f.key] = f.is_number ? json(f.number) : json(f.text);
  }
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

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
