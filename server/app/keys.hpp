#pragma once
// API keys and roles. A key is "wk_" + 64 hex digits (32 random bytes); only its SHA-256 is
// stored. Roles: device (its own user's sessions), operator (reads everything), admin (keys,
// deletion, everything). Keys travel only in the Authorization: Bearer header.
#include <optional>
#include <string>

#include "server/store/storage.hpp"

namespace wikaf::app {

struct Principal {
  std::string key_id;
  std::string role;  ///< "device" | "operator" | "admin"
  std::string user;
  bool is(const char* r) const { return role == r; }
};

struct NewKey {
  KeyRecord record;
  std::string secret;  ///< shown once
};

/// A fresh key (not stored yet).
NewKey make_key(const std::string& role, const std::string& user, const std::string& label);
/// The principal of a presented key: looked up by its SHA-256, the hashes compared in constant
/// time; null for unknown or revoked keys.
std::optional<Principal> verify_key(Storage& storage, const std::string& presented);
/// Makes sure an admin key exists. With env_key (WIKAF_ADMIN_KEY) that key is registered if it is
/// not yet; otherwise, if no admin key is active, one is created and its secret returned (to print
/// once). Returns "" when nothing new was generated; error set on failure.
std::string ensure_bootstrap_admin(Storage& storage, const std::string& env_key, std::string& error);

}  // namespace wikaf::app
