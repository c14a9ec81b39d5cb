#include "server/app/keys.hpp"

#include "server/app/crypto.hpp"
#include "server/app/session_manager.hpp"

namespace wikaf::app {

NewKey make_key(const std::string& role, const std::string& user, const std::string& label) {
  NewKey k;
  k.secret = "wk_" + to_hex(random_bytes(32));
  k.record.id = "k_" + to_hex(random_bytes(6));
  k.record.hash_hex = sha256_hex(k.secret);
  k.record.role = role;
  k.record.user = user;
  k.record.label = label;
  k.record.created_unix_s = unix_now_s();
  return k;
}

std::optional<Principal> verify_key(Storage& storage, const std::string& presented) {
  if (presented.empty() || presented.size() > 512) return std::nullopt;
  const std::string hash = sha256_hex(presented);
  auto rec = storage.key_by_hash(hash);
  if (!rec || !constant_time_equal(rec->hash_hex, hash) || rec->revoked_unix_s) return std::nullopt;
  return Principal{rec->id, rec->role, rec->user};
}

std::string ensure_bootstrap_admin(Storage& storage, const std::string& env_key, std::string& error) {
  if (!env_key.empty()) {
    const std::string hash = sha256_hex(env_key);
    if (auto rec = storage.key_by_hash(hash)) {
      if (rec->revoked_unix_s) error = "WIKAF_ADMIN_KEY is a revoked key";
      return "";
    }
    KeyRecord r;
    r.id = "k_env_" + hash.substr(0, 8);
    r.hash_hex = hash;
    r.role = "admin";
    r.user = "admin";
    r.label = "from WIKAF_ADMIN_KEY";
    r.created_unix_s = unix_now_s();
    WriteBatch b;
    b.insert_keys.push_back(r);
    error = storage.write(std::move(b));
    return "";
  }
  if (storage.active_admin_keys() > 0) return "";
  NewKey k = make_key("admin", "admin", "bootstrap");
  WriteBatch b;
  b.insert_keys.push_back(k.record);
  error = storage.write(std::move(b));
  return error.empty() ? k.secret : "";
}

}  // namespace wikaf::app
