#pragma once
// Operators' live feeds across a cluster: an estimate committed on one node reaches the feeds
// (WebSocket subscribers) on every other node. A node with feeds says so on the bus every
// kSubsRepeat_s ("subs NODE" on wikaf_nodes); while some other node has said so within
// 3 x kSubsRepeat_s, each node forwards its new estimates, batched every kRelayFlush_s, on
// wikaf_live (each notification at most kMaxNotifyPayloadBytes). A cluster without feeds sends
// nothing. The feeds are a view, not a record: estimates over kRelayQueueMax waiting are dropped
// and counted (the track in storage has them all).
// Payload: netstrings (LEN:BYTES,), the sender's node id, then for each estimate its session id,
// user, organisation and estimate JSON.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "server/api/ws_server.hpp"
#include "server/app/cluster_bus.hpp"

namespace wikaf::app {

inline constexpr double kSubsRepeat_s = 5.0;
inline constexpr double kRelayFlush_s = 0.1;
inline constexpr std::size_t kRelayQueueMax = 20000;

struct LiveItem {
  std::string session_id, user, org, estimate_json;
};
/// The wikaf_live payload of node's items, as many as fit from the front of items (at least one
/// unless it alone is too large: then it is skipped); *used says how many were consumed.
std::string encode_live_batch(const std::string& node, const std::deque<LiveItem>& items, std::size_t* used);
/// Decodes a payload; false if it is malformed.
bool decode_live_batch(const std::string& payload, std::string& node, std::vector<LiveItem>& items);

class LiveRelay {
 public:
  /// Registers on the bus (before bus.start()); ws must outlive the relay.
  LiveRelay(ClusterBus& bus, WsServer& ws, std::string node_id);
  ~LiveRelay();
  LiveRelay(const LiveRelay&) = delete;
  LiveRelay& operator=(const LiveRelay&) = delete;
  /// A new estimate committed on this node (after the local feeds got it).
  void estimate(const std::string& session_id, const std::string& user, const std::string& org,
                const std::string& estimate_json);
  std::uint64_t dropped() const;

 private:
  void loop();
  void on_nodes(const std::string& payload);
  void on_live(const std::string& payload);
  bool remote_feeds(double now_s);

  ClusterBus& bus_;
  WsServer& ws_;
  const std::string node_id_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<LiveItem> queue_;
  std::map<std::string, double> feeds_seen_s_;  ///< node -> when it last said it has feeds (steady clock)
  std::uint64_t dropped_ = 0;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace wikaf::app
