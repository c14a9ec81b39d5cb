#pragma once
// Structured logs: one JSON object per line on stderr. Keys and Authorization headers are never
// passed here.
#include <string>
#include <utility>
#include <vector>

namespace wikaf::app {

struct LogField {
  std::string key;
  std::string text;
  double number = 0.0;
  bool is_number = false;
  bool is_json = false;  ///< text is a JSON value to embed as is
  static LogField str(std::string k, std::string v) { return {std::move(k), std::move(v), 0.0, false, false}; }
  static LogField num(std::string k, double v) { return {std::move(k), "", v, true, false}; }
  static LogField raw(std::string k, std::string json_text) {
    return {std::move(k), std::move(json_text), 0.0, false, true};
  }
};
/// One structured log line: {"ts":..., "level":..., "event":..., fields...}.
std::string encode_log_line(const std::string& level, const std::string& event, const std::vector<LogField>& fields);

/// Sets the lowest level written ("debug", "info", "warn", "error"; default "info").
void set_log_level(const std::string& level);
void log_event(const std::string& level, const std::string& event, const std::vector<LogField>& fields = {});

}  // namespace wikaf::app
