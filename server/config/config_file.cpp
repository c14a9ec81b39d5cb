// The optional JSON configuration file and the printed configuration (nlohmann_json).
#include <string>

#include <nlohmann/json.hpp>

#include "server/config/service_config.hpp"

namespace wikaf::app {

using json = nlohmann::json;

bool apply_config_file(ServiceConfig& config, const std::string& text, std::string& error) {
  const json j = json::parse(text, nullptr, false);
  if (!j.is_object()) {
    error = "the configuration file must hold a JSON object";
    return false;
  }
  for (auto it = j.begin(); it != j.end(); ++it) {
    std::string value;
    if (it->is_string())
      value = it->get<std::string>();
    else if (it->is_boolean())
      value = it->get<bool>() ? "true" : "false";
    else if (it->is_number_integer())
      value = std::to_string(it->get<long long>());
    else if (it->is_number())
      value = json(it->get<double>()).dump();
    else {
      error = it.key() + ": must be a string, number or boolean";
      return false;
    }
    if (!apply_setting(config, it.key(), value, error)) return false;
  }
  return true;
}

std::string encode_config_masked(const ServiceConfig& c) {
  json j = {{"listen", c.listen_host + ":" + std::to_string(c.listen_port)},
            {"ws_port", c.ws_enabled ? json(c.ws_port) : json("off")},
            {"db", mask_database_password(c.db_path)},
            {"prefilter", c.prefilter},
            {"rules", c.rules_dir},
            {"dashboard_dir", c.dashboard_dir},
            {"phone_dir", c.phone_dir},
            {"synchronous", c.synchronous_full ? "full" : "normal"},
            {"http_threads", c.http_threads},
            {"keep_alive_max", c.keep_alive_max_count},
            {"listen_backlog", c.listen_backlog},
            {"keep_alive_timeout_s", c.keep_alive_timeout_s},
            {"write_timeout_s", c.write_timeout_s},
            {"head_timeout_s", c.head_timeout_s},
            {"body_min_rate_bytes_per_s", c.body_min_rate_bytes_per_s},
            {"max_connections", c.max_connections},
            {"max_connections_per_address", c.max_connections_per_address},
            {"proxy_protocol_from", address_list_text(c.proxy_protocol_from)},
            {"tls_cert", c.tls_cert},
            {"tls_key", c.tls_key},
            {"metrics_listen",
             c.metrics_port < 0 ? std::string("off") : c.metrics_host + ":" + std::to_string(c.metrics_port)},
            {"ws_auth_timeout_s", c.ws_auth_timeout_s},
            {"ws_queue_max_bytes", c.ws_queue_max_bytes},
            {"max_pending_bytes", c.max_pending_bytes},
            {"max_body_bytes", c.max_body_bytes},
            {"max_batch_epochs", c.max_batch_epochs},
            {"idle_timeout_s", c.idle_timeout_s},
            {"lease_s", c.lease_s},
            {"checkpoint_every_epochs", c.checkpoint_every_epochs},
            {"checkpoint_interval_s", c.checkpoint_interval_s},
            {"retention_days", c.retention_days},
            {"rate_per_s", c.rate_per_s},
            {"rate_burst", c.rate_burst},
            {"auth_failures_per_s", c.auth_failures_per_s},
            {"auth_failure_burst", c.auth_failure_burst},
            {"pairing_code_ttl_s", c.pairing_code_ttl_s},
            {"admin_key", c.admin_key.empty() ? "" : "***"},
            {"log_level", c.log_level},
            {"node_id", c.node_id}};
  return j.dump();
}

std::string setting_text(const ServiceConfig& config, const std::string& name) {
  const json j = json::parse(encode_config_masked(config));
  const auto it = j.find(name);
  if (it == j.end()) return "";
  return it->is_string() ? it->get<std::string>() : it->dump();
}

}  // namespace wikaf::app
