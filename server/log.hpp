#pragma once
// Structured logs: one JSON object per line on stderr. Keys and Authorization headers are never
// passed here.
#include <string>
#include <vector>

#include "server/api_json.hpp"

namespace wikaf::app {

/// Sets the lowest level written ("debug", "info", "warn", "error"; default "info").
void set_log_level(const std::string& level);
void log_event(const std::string& level, const std::string& event, const std::vector<LogField>& fields = {});

}  // namespace wikaf::app
