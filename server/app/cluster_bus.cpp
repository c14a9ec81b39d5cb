#include "server/app/cluster_bus.hpp"

namespace wikaf::app {

void ClusterBus::on(const std::string& channel, Handler handler) {
  std::unique_lock lock(mutex_);
  handlers_[channel].push_back(std::move(handler));
}

void ClusterBus::on_reconnect(std::function<void()> handler) {
  std::unique_lock lock(mutex_);
  reconnect_handlers_.push_back(std::move(handler));
}

void ClusterBus::start() {
  std::vector<std::string> channels;
  {
    std::shared_lock lock(mutex_);
    for (const auto& [channel, hs] : handlers_) channels.push_back(channel);
  }
  storage_.set_notification_handler(channels, [this](const std::string& channel, const std::string& payload) {
    std::shared_lock lock(mutex_);  // held while they run: stop() waits for them
    if (channel.empty()) {
      for (const auto& r : reconnect_handlers_) r();
    } else if (auto it = handlers_.find(channel); it != handlers_.end()) {
      for (const auto& h : it->second) h(payload);
    }
  });
}

void ClusterBus::stop() {
  std::unique_lock lock(mutex_);
  handlers_.clear();
  reconnect_handlers_.clear();
}

std::string ClusterBus::send(const std::string& channel, const std::string& payload) {
  if (payload.size() > kMaxNotifyPayloadBytes)
    return "a notification of " + std::to_string(payload.size()) + " bytes is over " +
           std::to_string(kMaxNotifyPayloadBytes);
  WriteBatch b;
  b.notify.emplace_back(channel, payload);
  return storage_.write(std::move(b));
}

}  // namespace wikaf::app
