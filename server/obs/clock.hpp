#pragma once
// Wall-clock time for records and logs (the engine takes time as a plain number).
#include <string>

namespace wikaf::app {

/// Seconds since the Unix epoch (UTC), from the system clock.
double unix_now_s();
/// unix_s as ISO 8601 UTC with milliseconds, e.g. "2026-12-23T16:22:33.000Z".
std::string iso_time(double unix_s);

}  // namespace wikaf::app
