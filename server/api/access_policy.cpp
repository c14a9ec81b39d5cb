#include "server/api/access_policy.hpp"

#include <algorithm>
#include <array>
#include <string_view>

namespace wikaf::app {
namespace {

constexpr std::array<const char*, 5> kKeyParameterNames = {"key", "api_key", "apikey", "access_token", "token"};

ApiProblem invalid_key() {
  return {401, "invalid_key", "the key is unknown or revoked", "Bearer error=\"invalid_token\"", std::nullopt};
}

}  // namespace

std::optional<double> RateLimiter::take(const std::string& key) {
  const auto now = std::chrono::steady_clock::now();
  std::lock_guard lock(mutex_);
  auto [it, fresh] = buckets_.try_emplace(key, Bucket{burst_, now});
  Bucket& b = it->second;
  if (!fresh) {
    b.tokens = std::min(burst_, b.tokens + rate_ * std::chrono::duration<double>(now - b.last).count());
    b.last = now;
  }
  if (b.tokens >= 1.0) {
    b.tokens -= 1.0;
    return std::nullopt;
  }
  return (1.0 - b.tokens) / rate_;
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
    case SubmitError::storage: return problem(503, "storage_unavailable");
  }
  return problem(500, "internal");
}

AccessPolicy::AccessPolicy(Storage& storage, Metrics& metrics, double rate_per_s, double rate_burst)
    : storage_(storage), metrics_(metrics), limiter_(rate_per_s, rate_burst) {}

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

std::optional<ApiProblem> AccessPolicy::authenticate_header(const std::string& authorization,
                                                            std::optional<Principal>& out) const {
  out.reset();
  if (authorization.rfind("Bearer ", 0) != 0 || authorization.size() <= 7)
    return ApiProblem{401, "unauthenticated", "an Authorization: Bearer key is required", "Bearer", std::nullopt};
  return authenticate_key(authorization.substr(7), out);
}

std::optional<ApiProblem> AccessPolicy::authenticate_key(const std::string& key, std::optional<Principal>& out) const {
  out = verify_key(storage_, key);
  if (!out) return invalid_key();
  return std::nullopt;
}

std::optional<ApiProblem> AccessPolicy::take_token(const Principal& p) {
  const std::optional<double> wait_s = limiter_.take(p.key_id);
  if (!wait_s) return std::nullopt;
  metrics_.add_rate_limited();
  return ApiProblem{429, "rate_limited", "too many requests for this key", "", wait_s};
}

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
  if (p.is("device") && session.user != p.user)
    return ApiProblem{403, "not_owner", "session " + session.id + " belongs to another user", "", std::nullopt};
  if (write && p.is("operator")) return ApiProblem{403, "forbidden", "operator keys are read-only", "", std::nullopt};
  return std::nullopt;
}

}  // namespace wikaf::app
