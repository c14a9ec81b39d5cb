#include "server/api/access_policy.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <string_view>

namespace wikaf::app {
namespace {

constexpr std::array<const char*, 5> kKeyParameterNames = {"key", "api_key", "apikey", "access_token", "token"};

ApiProblem invalid_key() {
  return {401, "invalid_key", "the key is unknown or revoked", "Bearer error=\"invalid_token\"", std::nullopt};
}

}  // namespace

RateLimiter::Bucket& RateLimiter::refilled(const std::string& key, std::chrono::steady_clock::time_point now) {
  if (buckets_.size() >= max_buckets_) prune(now);
  auto [it, fresh] = buckets_.try_emplace(key, Bucket{burst_, now});
  Bucket& b = it->second;
  if (!fresh) {
    b.tokens = std::min(burst_, b.tokens + rate_ * std::chrono::duration<double>(now - b.last).count());
    b.last = now;
  }
  return b;
}

void RateLimiter::prune(std::chrono::steady_clock::time_point now) {
  for (auto it = buckets_.begin(); it != buckets_.end();) {
    const double tokens = it->second.tokens + rate_ * std::chrono::duration<double>(now - it->second.last).count();
    it = tokens >= burst_ ? buckets_.erase(it) : std::next(it);  // full again: as good as new
  }
}

std::optional<double> RateLimiter::take(const std::string& key) {
  std::lock_guard lock(mutex_);
  Bucket& b = refilled(key, std::chrono::steady_clock::now());
  if (b.tokens >= 1.0) {
    b.tokens -= 1.0;
    return std::nullopt;
  }
  return (1.0 - b.tokens) / rate_;
}

std::optional<double> RateLimiter::wait_s(const std::string& key) {
  std::lock_guard lock(mutex_);
  const auto it = buckets_.find(key);
  if (it == buckets_.end()) return std::nullopt;
  const auto now = std::chrono::steady_clock::now();
  const double tokens =
      std::min(burst_, it->second.tokens + rate_ * std::chrono::duration<double>(now - it->second.last).count());
  if (tokens >= 1.0) return std::nullopt;
  return (1.0 - tokens) / rate_;
}

void RateLimiter::charge(const std::string& key, double tokens) {
  if (!(tokens > 0)) return;
  std::lock_guard lock(mutex_);
  refilled(key, std::chrono::steady_clock::now()).tokens -= tokens;
}

std::size_t RateLimiter::buckets() const {
  std::lock_guard lock(mutex_);
  return buckets_.size();
}

std::string address_bucket(const std::string& remote_addr) {
  in6_addr a{};
  if (remote_addr.find(':') == std::string::npos || inet_pton(AF_INET6, remote_addr.c_str(), &a) != 1)
    return remote_addr;
  if (IN6_IS_ADDR_V4MAPPED(&a)) return remote_addr.substr(remote_addr.rfind(':') + 1);  // ::ffff:1.2.3.4
  char prefix[32];  // "xxxx:xxxx:xxxx:xxxx::/64" and its NUL: 25
  std::snprintf(prefix, sizeof prefix, "%02x%02x:%02x%02x:%02x%02x:%02x%02x::/64", a.s6_addr[0], a.s6_addr[1],
                a.s6_addr[2], a.s6_addr[3], a.s6_addr[4], a.s6_addr[5], a.s6_addr[6], a.s6_addr[7]);
  return prefix;
}

std::optional<ApiProblem> submit_problem(const SubmitResult& r) {
  const auto problem = [&](int status, const char* code) {
    return ApiProblem{status, code, r.detail, "", std::nullopt};
  };
  switch (r.error) {
    case SubmitError::none: return std::nullopt;
    case SubmitError::not_found: return problem(404, "session_not_found");
    case SubmitError::closed: return problem(409, "session_closed");
    case SubmitError::time_backwards: return problem(409, "time_backwards");
    case SubmitError::seq_out_of_order: return problem(409, "seq_out_of_order");
    case SubmitError::seq_reused: return problem(409, "seq_reused");
    case SubmitError::storage: return problem(503, "storage_unavailable");
    case SubmitError::not_owner:  // another node serves the session: retry in a second (HAProxy routes it)
      return ApiProblem{503, "session_moving", r.detail, "", kNotOwnerRetryAfter_s};
  }
  return problem(500, "internal");
}

AccessPolicy::AccessPolicy(Storage& storage, Metrics& metrics, AccessLimits limits)
    : storage_(storage),
      metrics_(metrics),
      limiter_(limits.rate_per_s, limits.rate_burst),
      auth_failures_(limits.auth_failures_per_s, limits.auth_failure_burst) {}

std::optional<ApiProblem> AccessPolicy::key_in_url(const std::function<bool(const std::string&)>& has_parameter) {
  for (const char* name : kKeyParameterNames)
    if (has_parameter(name))
      return ApiProblem{400, "key_in_url", "keys are accepted in the Authorization: Bearer header only", "",
                        std::nullopt};
  return std::nullopt;
}

std::optional<ApiProblem> AccessPolicy::key_in_target(const std::string& target) {
  const auto q = target.find('?');
  if (q == std::string::npos) return std::nullopt;
  std::vector<std::string> names;
  std::string_view query(target);
  query.remove_prefix(q + 1);
  while (!query.empty()) {
    const auto amp = query.find('&');
    const std::string_view pair = query.substr(0, amp);
    names.emplace_back(pair.substr(0, pair.find('=')));
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return key_in_url(
      [&](const std::string& name) { return std::find(names.begin(), names.end(), name) != names.end(); });
}

std::optional<ApiProblem> AccessPolicy::failures_exceeded(const std::string& remote_addr) {
  const std::optional<double> wait_s = auth_failures_.wait_s(address_bucket(remote_addr));
  if (!wait_s) return std::nullopt;
  metrics_.add_auth_limited();
  return ApiProblem{429, "too_many_failures", "too many failed authentications from this address", "", wait_s};
}

ApiProblem AccessPolicy::failed(const std::string& remote_addr, ApiProblem problem) {
  metrics_.add_auth_failure();
  auth_failures_.take(address_bucket(remote_addr));
  return problem;
}

std::optional<ApiProblem> AccessPolicy::authenticate_header(const std::string& authorization,
                                                            const std::string& remote_addr,
                                                            std::optional<Principal>& out) {
  out.reset();
  if (authorization.rfind("Bearer ", 0) != 0 || authorization.size() <= 7)
    return refuse_unauthenticated(remote_addr, "an Authorization: Bearer key is required");
  return authenticate_key(authorization.substr(7), remote_addr, out);
}

std::optional<ApiProblem> AccessPolicy::authenticate_key(const std::string& key, const std::string& remote_addr,
                                                         std::optional<Principal>& out) {
  out.reset();
  if (auto refused = failures_exceeded(remote_addr)) return refused;
  out = verify_key(storage_, key);
  if (!out) return failed(remote_addr, invalid_key());
  return std::nullopt;
}

std::optional<ApiProblem> AccessPolicy::refuse_unauthenticated(const std::string& remote_addr,
                                                               const std::string& detail) {
  if (auto refused = failures_exceeded(remote_addr)) return refused;
  return failed(remote_addr, ApiProblem{401, "unauthenticated", detail, "Bearer", std::nullopt});
}

std::optional<ApiProblem> AccessPolicy::take_token(const Principal& p) {
  const std::optional<double> wait_s = limiter_.take(p.key_id);
  if (!wait_s) return std::nullopt;
  metrics_.add_rate_limited();
  return ApiProblem{429, "rate_limited", "too many requests for this key", "", wait_s};
}

void AccessPolicy::charge(const Principal& p, double tokens) { limiter_.charge(p.key_id, tokens); }

bool AccessPolicy::allowed(const Principal& p, Access access) {
  if (access == Access::public_ || p.is("admin")) return true;
  switch (access) {
    case Access::reader: return p.is("operator") || p.is("device");
    case Access::writer: return p.is("device");
    case Access::operator_: return p.is("operator");
    default: return false;
  }
}

std::optional<ApiProblem> AccessPolicy::require(const Principal& p, Access access, const std::string& detail) {
  if (allowed(p, access)) return std::nullopt;
  return ApiProblem{403, "forbidden", detail, "", std::nullopt};
}

std::optional<ApiProblem> AccessPolicy::may_use_session(const Principal& p, const SessionRecord& session, bool write) {
  // Another organisation's session is answered as if it did not exist, so that its id leaks nothing.
  if (!p.is("admin") && session.org != p.org)
    return ApiProblem{404, "session_not_found", "no session " + session.id, "", std::nullopt};
  if (p.is("device") && session.user != p.user)
    return ApiProblem{403, "not_owner", "session " + session.id + " belongs to another user", "", std::nullopt};
  if (write && p.is("operator")) return ApiProblem{403, "forbidden", "operator keys are read-only", "", std::nullopt};
  return std::nullopt;
}

}  // namespace wikaf::app
