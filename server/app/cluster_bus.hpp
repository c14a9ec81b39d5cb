#pragma once
// Messages between the nodes of a cluster that share one store: a dispatcher by channel over the
// storage's notifications (PostgreSQL LISTEN/NOTIFY; with SQLite, this process only). A message is
// sent in its own write batch and delivered to every node, the sender included, after the commit;
// a node that was not listening then (down, reconnecting) does not get it, so every use is a hint
// that the state in storage makes good: a handoff request repeats while the request waits, a node
// announces itself again after each pause, a rule-base activation is read from storage.
// Channels:
//   wikaf_handoff  "SESSION NODE"    NODE asks the session's holder to give it up
//   wikaf_nodes    "up NODE"         NODE started, or found its leases lost (back from a pause)
//                  "subs NODE"       NODE has operators' live feeds (repeated every kSubsRepeat_s)
//   wikaf_rules    "VERSION"         a rule base was activated (the newest stored activation rules)
//   wikaf_live     a JSON array of live estimates for the operators' feeds on other nodes
//   wikaf_erased   "session ID REASON"  the session's data was deleted (REASON "deleted" or
//                                       "expired"); the node that runs it forgets it
//                  "user NAME"          the user was erased; the nodes forget the user's sessions
//                  sent in the deleting write itself, so it is heard only once the data is gone
#include <functional>
#include <map>
#include <mutex>
#include <shared_mutex>
#include <string>
#include <vector>

#include "server/store/storage.hpp"

namespace wikaf::app {

inline constexpr const char* kChannelHandoff = "wikaf_handoff";
inline constexpr const char* kChannelNodes = "wikaf_nodes";
inline constexpr const char* kChannelRules = "wikaf_rules";
inline constexpr const char* kChannelLive = "wikaf_live";
inline constexpr const char* kChannelErased = "wikaf_erased";
// A payload is at most kMaxNotifyPayloadBytes (storage.hpp).

class ClusterBus {
 public:
  explicit ClusterBus(Storage& storage) : storage_(storage) {}
  /// The handler gets each payload of the channel on the storage's notification thread: it must
  /// return quickly (hand longer work to a thread of its own). Register before start().
  using Handler = std::function<void(const std::string& payload)>;
  void on(const std::string& channel, Handler handler);
  /// Called after the listening connection was lost and re-established (messages may be missed).
  void on_reconnect(std::function<void()> handler);
  /// Installs the dispatcher as the storage's notification handler for the registered channels.
  void start();
  /// Sends a message to every node; "" once committed, else the error. A payload over
  /// kMaxNotifyPayloadBytes is refused.
  std::string send(const std::string& channel, const std::string& payload);
  /// Unregisters every handler; once it returns, none runs or will run (before the objects the
  /// handlers call are destroyed).
  void stop();

 private:
  Storage& storage_;
  std::shared_mutex mutex_;  ///< shared while handlers run, unique to change them
  std::map<std::string, std::vector<Handler>> handlers_;
  std::vector<std::function<void()>> reconnect_handlers_;
};

}  // namespace wikaf::app
