#pragma once
// One layer of authentication, access and rate limiting for both transports, REST and WebSocket:
// the key comes in the Authorization header (never in the URL), its role is held against what is
// asked, each request or message takes a token from the key's bucket, and a session is used only
// by whom it belongs to. Every check answers with a problem (status, stable code, detail) that the
// transport writes in its own form: an application/problem+json response, or an
// {"type":"error"} message.
#include <chrono>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "server/app/keys.hpp"
#include "server/app/session_manager.hpp"
#include "server/obs/metrics.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

/// A refusal: HTTP status, stable code, a sentence for people, and what HTTP sends beside it.
struct ApiProblem {
  int status = 0;
  std::string code;
  std::string detail;
  std::string www_authenticate;         ///< a 401's WWW-Authenticate value ("" = none)
  std::optional<double> retry_after_s;  ///< a 429's wait until the key's next token
};

/// Who may do something: everyone, device/operator/admin (read), device/admin (write),
/// operator/admin, admin.
enum class Access { public_, reader, writer, operator_, admin };

/// A token bucket per name (a key id, a source address): rate tokens per second up to burst. A
/// bucket may go into debt (charge), so that an expensive request is paid for after it ran. Buckets
/// that have refilled are dropped once more than max_buckets exist, so that names an attacker
/// invents cannot grow the table without bound.
class RateLimiter {
 public:
  RateLimiter(double rate_per_s, double burst, std::size_t max_buckets = 100000)
      : rate_(rate_per_s), burst_(burst), max_buckets_(max_buckets) {}
  /// Takes a token; if none is left returns the seconds until one will be.
  std::optional<double> take(const std::string& key);
  /// The seconds until the bucket holds a token, or nullopt if it holds one now; takes nothing.
  std::optional<double> wait_s(const std::string& key);
  /// Takes tokens more (a request's cost beyond its first token); the bucket may go below zero.
  void charge(const std::string& key, double tokens);
  std::size_t buckets() const;

 private:
  struct Bucket {
    double tokens;
    std::chrono::steady_clock::time_point last;
  };
  /// The bucket of key, refilled up to now (created full).
  Bucket& refilled(const std::string& key, std::chrono::steady_clock::time_point now);
  void prune(std::chrono::steady_clock::time_point now);
  double rate_, burst_;
  std::size_t max_buckets_;
  mutable std::mutex mutex_;
  std::unordered_map<std::string, Bucket> buckets_;
};

/// The name a source address is limited by: an IPv4 address as it is, an IPv6 address by its /64
/// prefix (one host holds a whole /64), anything else as it is.
std::string address_bucket(const std::string& remote_addr);

/// The limits of AccessPolicy.
struct AccessLimits {
  double rate_per_s = 100;  ///< each key's bucket: refill, requests or messages per second
  double rate_burst = 200;  ///< each key's bucket: capacity
  /// Failed authentications per source address (a missing, unknown or revoked key): refill per
  /// second and capacity; beyond them the address is answered 429 before any key is looked up.
  double auth_failures_per_s = 1;
  double auth_failure_burst = 20;
};

/// What a read costs beyond its first token: one token per kStoredEpochsPerToken epochs read from
/// the store, and one per kReplayedEpochsPerToken epochs run through the engine again (a smoothed
/// track replays the whole session; measured about 10x the work of reading an epoch).
constexpr double kStoredEpochsPerToken = 100;
constexpr double kReplayedEpochsPerToken = 10;

/// The wait a session_moving answer (503) asks for, s: a takeover or handoff takes well under it.
inline constexpr double kNotOwnerRetryAfter_s = 1.0;
/// Retry-After of a smoothed track answered busy (SessionManager::kSmoothedTracksAtOnce taken).
inline constexpr double kSmoothedTrackRetryAfter_s = 1.0;
/// The problem of a failed submit (SubmitResult::error), the same over both transports: 404
/// session_not_found, 409 session_closed / time_backwards / seq_out_of_order / seq_reused, 503
/// storage_unavailable, 503 session_moving with Retry-After (a cluster: another node serves the
/// session); nullopt when it succeeded.
std::optional<ApiProblem> submit_problem(const SubmitResult& r);

class AccessPolicy {
 public:
  /// limits.rate_per_s and rate_burst: each key's token bucket, shared by its REST requests and its
  /// WebSocket messages; limits.auth_*: the failed authentications of each source address.
  AccessPolicy(Storage& storage, Metrics& metrics, AccessLimits limits);

  /// 400 key_in_url if the URL's query has a parameter that would carry a key (key, api_key,
  /// apikey, access_token, token); has_parameter answers for one name.
  static std::optional<ApiProblem> key_in_url(const std::function<bool(const std::string&)>& has_parameter);
  /// The same for a request target as sent ("/v1/ws?token=..."): its query's parameter names.
  static std::optional<ApiProblem> key_in_target(const std::string& target);

  /// From an Authorization header of a client at remote_addr: the principal of "Bearer KEY", or
  /// 401 unauthenticated (no bearer key) / invalid_key (unknown or revoked), or 429
  /// too_many_failures when the address has failed too often (its key is then not looked up).
  /// Every 401 takes a token from the address's bucket.
  std::optional<ApiProblem> authenticate_header(const std::string& authorization, const std::string& remote_addr,
                                                std::optional<Principal>& out);
  /// A key as presented (a WebSocket auth message) by a client at remote_addr: the principal, or
  /// 401 invalid_key, or 429 too_many_failures, as authenticate_header.
  std::optional<ApiProblem> authenticate_key(const std::string& key, const std::string& remote_addr,
                                             std::optional<Principal>& out);
  /// A message that needs a key, on a connection at remote_addr that has none: 401 unauthenticated
  /// (counted as a failed authentication), or 429 too_many_failures.
  std::optional<ApiProblem> refuse_unauthenticated(const std::string& remote_addr, const std::string& detail);
  /// 429 too_many_failures if the address has failed to authenticate too often (a pairing claim
  /// asks before it looks its code up).
  std::optional<ApiProblem> failures_exceeded(const std::string& remote_addr);
  /// Counts a failed authentication of the address (a wrong pairing code) and returns the problem.
  ApiProblem failed(const std::string& remote_addr, ApiProblem problem);

  /// One request or message of the key: 429 rate_limited, with the wait, when its bucket is empty
  /// (counted in the metrics).
  std::optional<ApiProblem> take_token(const Principal& p);
  /// The cost of a request beyond its first token, in tokens (fractions are kept): its key's
  /// bucket may go into debt, and the key's next requests wait until it has paid.
  void charge(const Principal& p, double tokens);

  /// Whether the principal's role may do what access asks.
  static bool allowed(const Principal& p, Access access);
  /// 403 forbidden with detail when allowed() says no.
  static std::optional<ApiProblem> require(const Principal& p, Access access, const std::string& detail);
  /// Whether the principal may use the session: 404 session_not_found (a device or operator key,
  /// another organisation's session: as if it did not exist), 403 not_owner (a device key, another
  /// user's session of its organisation), 403 forbidden (an operator key, for writing).
  static std::optional<ApiProblem> may_use_session(const Principal& p, const SessionRecord& session, bool write);

 private:
  Storage& storage_;
  Metrics& metrics_;
  RateLimiter limiter_;
  RateLimiter auth_failures_;
};

}  // namespace wikaf::app
