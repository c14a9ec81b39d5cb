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

/// A token bucket per key: rate tokens per second up to burst.
class RateLimiter {
 public:
  RateLimiter(double rate_per_s, double burst) : rate_(rate_per_s), burst_(burst) {}
  /// Takes a token; if none is left returns the seconds until one will be.
  std::optional<double> take(const std::string& key);

 private:
  struct Bucket {
    double tokens;
    std::chrono::steady_clock::time_point last;
  };
  double rate_, burst_;
  std::mutex mutex_;
  std::unordered_map<std::string, Bucket> buckets_;
};

/// The problem of a failed submit (SubmitResult::error), the same over both transports: 404
/// session_not_found, 409 session_closed / time_backwards / seq_out_of_order, 503
/// storage_unavailable; nullopt when it succeeded.
std::optional<ApiProblem> submit_problem(const SubmitResult& r);

class AccessPolicy {
 public:
  /// rate_per_s and rate_burst: each key's token bucket, shared by its REST requests and its
  /// WebSocket messages.
  AccessPolicy(Storage& storage, Metrics& metrics, double rate_per_s, double rate_burst);

  /// 400 key_in_url if the URL's query has a parameter that would carry a key (key, api_key,
  /// apikey, access_token, token); has_parameter answers for one name.
  static std::optional<ApiProblem> key_in_url(const std::function<bool(const std::string&)>& has_parameter);
  /// The same for a request target as sent ("/v1/ws?token=..."): its query's parameter names.
  static std::optional<ApiProblem> key_in_target(const std::string& target);

  /// From an Authorization header: the principal of "Bearer KEY", or 401 unauthenticated (no
  /// bearer key) / invalid_key (unknown or revoked).
  std::optional<ApiProblem> authenticate_header(const std::string& authorization, std::optional<Principal>& out) const;
  /// A key as presented (a WebSocket auth message): the principal or 401 invalid_key.
  std::optional<ApiProblem> authenticate_key(const std::string& key, std::optional<Principal>& out) const;

  /// One request or message of the key: 429 rate_limited, with the wait, when its bucket is empty
  /// (counted in the metrics).
  std::optional<ApiProblem> take_token(const Principal& p);

  /// Whether the principal's role may do what access asks.
  static bool allowed(const Principal& p, Access access);
  /// 403 forbidden with detail when allowed() says no.
  static std::optional<ApiProblem> require(const Principal& p, Access access, const std::string& detail);
  /// Whether the principal may use the session: 403 not_owner (a device key, another user's
  /// session), 403 forbidden (an operator key, for writing).
  static std::optional<ApiProblem> may_use_session(const Principal& p, const SessionRecord& session, bool write);

 private:
  Storage& storage_;
  Metrics& metrics_;
  RateLimiter limiter_;
};

}  // namespace wikaf::app
