#include "server/api/live_relay.hpp"

#include <chrono>

namespace wikaf::app {

namespace {

double steady_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

void put_netstring(std::string& out, const std::string& s) {
  out += std::to_string(s.size());
  out += ':';
  out += s;
  out += ',';
}

std::size_t netstring_size(const std::string& s) { return std::to_string(s.size()).size() + s.size() + 2; }

/// Reads one netstring at pos; false if there is none well formed.
bool get_netstring(const std::string& in, std::size_t& pos, std::string& out) {
  std::size_t len = 0, digits = 0;
  while (pos < in.size() && in[pos] >= '0' && in[pos] <= '9') {
    if (++digits > 5) return false;  // a payload is under 8,000 bytes
    len = len * 10 + static_cast<std::size_t>(in[pos++] - '0');
  }
  if (digits == 0 || pos >= in.size() || in[pos] != ':' || in.size() - pos - 1 < len + 1) return false;
  out.assign(in, pos + 1, len);
  pos += len + 1;
  if (in[pos] != ',') return false;
  ++pos;
  return true;
}

}  // namespace

std::string encode_live_batch(const std::string& node, const std::deque<LiveItem>& items, std::size_t* used) {
  std::string out;
  put_netstring(out, node);
  std::size_t n = 0;
  for (const LiveItem& it : items) {
    const std::size_t size = netstring_size(it.session_id) + netstring_size(it.user) + netstring_size(it.org) +
                             netstring_size(it.estimate_json);
    if (out.size() + size > kMaxNotifyPayloadBytes) {
      if (n == 0 && netstring_size(node) + size > kMaxNotifyPayloadBytes) n = 1;  // too large alone: skipped
      break;
    }
    put_netstring(out, it.session_id);
    put_netstring(out, it.user);
    put_netstring(out, it.org);
    put_netstring(out, it.estimate_json);
    ++n;
  }
  *used = n;
  return out;
}

bool decode_live_batch(const std::string& payload, std::string& node, std::vector<LiveItem>& items) {
  std::size_t pos = 0;
  if (!get_netstring(payload, pos, node)) return false;
  while (pos < payload.size()) {
    LiveItem it;
    if (!get_netstring(payload, pos, it.session_id) || !get_netstring(payload, pos, it.user) ||
        !get_netstring(payload, pos, it.org) || !get_netstring(payload, pos, it.estimate_json))
      return false;
    items.push_back(std::move(it));
  }
  return true;
}

LiveRelay::LiveRelay(ClusterBus& bus, WsServer& ws, std::string node_id)
    : bus_(bus), ws_(ws), node_id_(std::move(node_id)) {
  bus_.on(kChannelNodes, [this](const std::string& p) { on_nodes(p); });
  bus_.on(kChannelLive, [this](const std::string& p) { on_live(p); });
  thread_ = std::thread([this] { loop(); });
}

LiveRelay::~LiveRelay() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

std::uint64_t LiveRelay::dropped() const {
  std::lock_guard lock(mutex_);
  return dropped_;
}

bool LiveRelay::remote_feeds(double now_s) {
  for (const auto& [node, seen_s] : feeds_seen_s_)
    if (node != node_id_ && now_s - seen_s < 3 * kSubsRepeat_s) return true;
  return false;
}

void LiveRelay::estimate(const std::string& session_id, const std::string& user, const std::string& org,
                         const std::string& estimate_json) {
  std::lock_guard lock(mutex_);
  if (!remote_feeds(steady_s())) return;
  if (queue_.size() >= kRelayQueueMax) {
    ++dropped_;
    return;
  }
  queue_.push_back({session_id, user, org, estimate_json});
}

void LiveRelay::on_nodes(const std::string& payload) {
  if (!payload.starts_with("subs ")) return;
  std::lock_guard lock(mutex_);
  feeds_seen_s_[payload.substr(5)] = steady_s();
}

void LiveRelay::on_live(const std::string& payload) {
  std::string node;
  std::vector<LiveItem> items;
  if (!decode_live_batch(payload, node, items) || node == node_id_) return;
  for (const LiveItem& it : items) ws_.publish(it.session_id, it.user, it.org, it.estimate_json);
}

void LiveRelay::loop() {
  double next_announce_s = 0.0;
  std::unique_lock lock(mutex_);
  while (!stopping_) {
    cv_.wait_for(lock, std::chrono::duration<double>(kRelayFlush_s));
    if (stopping_) break;
    std::deque<LiveItem> batch;
    batch.swap(queue_);
    lock.unlock();
    const double now_s = steady_s();
    if (now_s >= next_announce_s) {
      if (ws_.subscriber_count() > 0) bus_.send(kChannelNodes, "subs " + node_id_);
      next_announce_s = now_s + kSubsRepeat_s;
    }
    while (!batch.empty()) {
      std::size_t used = 0;
      const std::string payload = encode_live_batch(node_id_, batch, &used);
      if (used == 0) break;
      if (payload.size() > netstring_size(node_id_)) bus_.send(kChannelLive, payload);
      batch.erase(batch.begin(), batch.begin() + static_cast<std::ptrdiff_t>(used));
    }
    lock.lock();
  }
}

}  // namespace wikaf::app
