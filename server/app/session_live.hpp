#pragma once
// SessionManager's per-session record in memory, shared by session_manager.cpp and
// session_ownership.cpp (not part of the interface).
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

#include "engine/session.hpp"
#include "server/app/session_manager.hpp"

namespace wikaf::app {

inline double steady_now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct SessionManager::Live {
  Live(std::string user, std::string organisation) : owner(std::move(user)), org(std::move(organisation)) {}
  const std::string owner;  ///< record.user, readable without the mutex
  const std::string org;    ///< record.org, readable without the mutex
  std::mutex mutex;
  SessionRecord record;  ///< progress as committed
  SessionSetup setup;
  std::unique_ptr<engine::Session> engine;
  std::string rule_version;         ///< the rule base judging this session's epochs
  bool rule_switch_stored = false;  ///< whether that choice is stored (at least one switch row)
  double last_activity_s = 0.0;     ///< steady clock
  bool closed = false;
  bool superseded = false;              ///< replaced by rebuild(): find the session again
  std::int64_t checkpoint_after_n = 0;  ///< the epoch the last checkpoint stands after (0: none)
  double checkpoint_at_s = 0.0;         ///< when it was stored (or the session built here), steady clock
  // A cluster's (options.node_id set):
  std::int64_t token = 0;  ///< the fencing token of the lease this node holds
  std::string taken_from;  ///< the node that held the session before, if any (hand-back)
  /// Given up to another node (or found taken): requests still queued answer not_owner, and the
  /// next request takes the session anew.
  std::atomic<bool> moved{false};
};

}  // namespace wikaf::app
