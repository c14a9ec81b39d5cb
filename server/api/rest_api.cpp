#include "server/api/rest_api.hpp"

#include <cmath>
#include <cstdlib>

#include "engine/characteristic.hpp"
#include "server/codec/api_json.hpp"
#include "server/app/crypto.hpp"
#include "server/codec/json_codec.hpp"
#include "server/obs/log.hpp"

namespace wikaf::app {
namespace {

const char* title_of(int status) {
  switch (status) {
    case 400: return "Bad Request";
    case 401: return "Unauthorized";
    case 403: return "Forbidden";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 409: return "Conflict";
    case 411: return "Length Required";
    case 414: return "URI Too Long";
    case 413: return "Content Too Large";
    case 415: return "Unsupported Media Type";
    case 422: return "Unprocessable Content";
    case 429: return "Too Many Requests";
    case 500: return "Internal Server Error";
    case 503: return "Service Unavailable";
    default: return "Error";
  }
}

HttpResponse json_response(int status, std::string body) {
  return HttpResponse{status, "application/json", std::move(body), {}};
}

/// The media type without parameters, lower case.
std::string media_type(const HttpRequest& req) {
  std::string t = req.header("content-type");
  if (auto semi = t.find(';'); semi != std::string::npos) t = t.substr(0, semi);
  while (!t.empty() && t.back() == ' ') t.pop_back();
  for (char& c : t) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return t;
}

bool is_json(const HttpRequest& req) { return media_type(req) == "application/json"; }

/// Parses an optional boolean query parameter (the document's `type: boolean`: "true" or "false");
/// false if present and anything else (a "maybe" is refused, not read as false).
bool query_boolean(const HttpRequest& req, const char* name, bool& out) {
  auto v = req.query_value(name);
  if (!v) return true;
  if (*v != "true" && *v != "false") return false;
  out = *v == "true";
  return true;
}

HttpResponse boolean_problem(const char* name) {
  return problem(400, "malformed", std::string(name) + " must be true or false", {{name, "must be true or false"}});
}

/// Parses an optional number query parameter; false if present and not a finite number.
bool query_number(const HttpRequest& req, const char* name, std::optional<double>& out) {
  auto v = req.query_value(name);
  if (!v) return true;
  char* end = nullptr;
  const double d = std::strtod(v->c_str(), &end);
  if (v->empty() || end != v->c_str() + v->size() || !std::isfinite(d)) return false;  // whole text, no NUL
  out = d;
  return true;
}

bool query_integer(const HttpRequest& req, const char* name, long long lo, long long hi, long long& out) {
  auto v = req.query_value(name);
  if (!v) return true;
  char* end = nullptr;
  const long long n = std::strtoll(v->c_str(), &end, 10);
  if (v->empty() || end != v->c_str() + v->size() || n < lo || n > hi) return false;
  out = n;
  return true;
}

/// The path as it may be logged: a segment that looks like a key (pasted into a URL) is masked.
std::string loggable_path(const std::string& path) {
  std::string out;
  for (std::size_t start = 0; start <= path.size();) {
    const std::size_t end = std::min(path.find('/', start), path.size());
    const std::string seg = path.substr(start, end - start);
    out += seg.find("wk_") != std::string::npos ? std::string("[redacted]") : seg;
    if (end < path.size()) out += '/';
    start = end + 1;
  }
  return out;
}

HttpResponse decode_problem(const DecodeError& e) {
  return problem(e.out_of_range ? 422 : 400, e.out_of_range ? "out_of_range" : "malformed", e.text(),
                 {{e.field, e.message}});
}

}  // namespace

namespace {
/// The text with every byte that is not part of a well-formed UTF-8 sequence replaced by U+FFFD
/// (a problem's detail may quote a path or an id the client sent; JSON must be UTF-8).
std::string utf8_clean(const std::string& in) {
  std::string out;
  out.reserve(in.size());
  for (std::size_t i = 0; i < in.size();) {
    const auto c = static_cast<unsigned char>(in[i]);
    std::size_t n = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xe ? 3 : (c >> 3) == 0x1e ? 4 : 0;
    bool ok = n > 0 && i + n <= in.size();
    std::uint32_t cp = n == 1 ? c : n == 2 ? (c & 0x1f) : n == 3 ? (c & 0x0f) : (c & 0x07);
    for (std::size_t k = 1; ok && k < n; ++k) {
      const auto d = static_cast<unsigned char>(in[i + k]);
      ok = (d >> 6) == 0x2;
      cp = (cp << 6) | (d & 0x3f);
    }
    ok = ok && !(n == 2 && cp < 0x80) && !(n == 3 && cp < 0x800) && !(n == 4 && (cp < 0x10000 || cp > 0x10ffff)) &&
         !(cp >= 0xd800 && cp <= 0xdfff);
    if (ok) {
      out.append(in, i, n);
      i += n;
    } else {
      out += "\xEF\xBF\xBD";
      ++i;
    }
  }
  return out;
}
}  // namespace

/// Requests slower than this are logged at info (others at debug).
constexpr double kSlowRequest_s = 0.5;

HttpResponse problem(const ApiProblem& p) {
  HttpResponse res = problem(p.status, p.code, p.detail);
  if (!p.www_authenticate.empty()) res.headers.emplace_back("WWW-Authenticate", p.www_authenticate);
  if (p.retry_after_s)
    res.headers.emplace_back("Retry-After", std::to_string(static_cast<long long>(std::ceil(*p.retry_after_s))));
  return res;
}

HttpResponse problem(int status, const std::string& code, const std::string& detail,
                     const std::vector<std::pair<std::string, std::string>>& errors) {
  std::vector<std::pair<std::string, std::string>> clean;
  for (const auto& [field, message] : errors) clean.emplace_back(utf8_clean(field), utf8_clean(message));
  return HttpResponse{status,
                      "application/problem+json",
                      encode_problem(status, code, title_of(status), utf8_clean(detail), clean),
                      {}};
}

RestApi::RestApi(Storage& storage, SessionManager& sessions, Metrics& metrics, AccessPolicy& policy,
                 RestApiOptions options)
    : storage_(storage), sessions_(sessions), metrics_(metrics), policy_(policy), options_(options) {}

const std::vector<RestApi::Route>& RestApi::routes() {
  static const std::vector<Route> all = {
      {"GET", "/livez", Access::public_, &RestApi::livez},
      {"GET", "/readyz", Access::public_, &RestApi::readyz},
      {"GET", "/metrics", Access::operator_, &RestApi::metrics},
      {"POST", "/v1/sessions", Access::writer, &RestApi::open_session},
      {"GET", "/v1/sessions", Access::operator_, &RestApi::list_sessions},
      {"GET", "/v1/sessions/{id}", Access::reader, &RestApi::get_session},
      {"DELETE", "/v1/sessions/{id}", Access::writer, &RestApi::close_session},
      {"DELETE", "/v1/sessions/{id}/data", Access::admin, &RestApi::delete_session_data},
      {"POST", "/v1/sessions/{id}/epochs", Access::writer, &RestApi::post_epochs},
      {"GET", "/v1/sessions/{id}/track", Access::reader, &RestApi::get_track},
      {"POST", "/v1/keys", Access::admin, &RestApi::create_key},
      {"GET", "/v1/keys", Access::admin, &RestApi::list_keys},
      {"DELETE", "/v1/keys/{id}", Access::admin, &RestApi::revoke_key},
      {"DELETE", "/v1/users/{user}", Access::admin, &RestApi::erase_user},
      {"POST", "/v1/pairing-codes", Access::operator_, &RestApi::create_pairing_code},
      {"POST", "/v1/pairing-codes/claim", Access::public_, &RestApi::claim_pairing_code},
      {"POST", "/v1/buildings", Access::admin, &RestApi::create_building},
      {"GET", "/v1/buildings", Access::reader, &RestApi::list_buildings},
      {"GET", "/v1/buildings/{id}", Access::reader, &RestApi::get_building},
      {"POST", "/v1/buildings/{id}/calibrations", Access::admin, &RestApi::post_calibration},
      {"GET", "/v1/buildings/{id}/characteristics", Access::reader, &RestApi::list_characteristics},
      {"GET", "/v1/rules", Access::operator_, &RestApi::get_rules},
      {"POST", "/v1/rules", Access::admin, &RestApi::post_rules},
      {"POST", "/v1/rules/check", Access::admin, &RestApi::check_rules},
      {"GET", "/v1/rules/versions/{version}", Access::operator_, &RestApi::get_rule_version},
  };
  return all;
}

std::vector<std::pair<std::string, std::string>> RestApi::route_table() {
  std::vector<std::pair<std::string, std::string>> out;
  for (const Route& r : routes()) out.emplace_back(r.method, r.pattern);
  return out;
}

void RestApi::install(HttpServer& server) {
  for (const Route& r : routes())
    server.route(r.method, r.pattern, [this, &r](const HttpRequest& req) { return serve(r, req); });
  server.set_fallback([this](const HttpRequest& req, int status) {
    HttpResponse res;
    switch (status) {
      case 404: res = problem(404, "not_found", "no route " + req.method + " " + req.path); break;
      case 405: res = problem(405, "method_not_allowed", req.method + " is not allowed on " + req.path); break;
      case 413: res = problem(413, "body_too_large", "the request body is larger than the limit"); break;
      case 503: res = problem(503, "overloaded", "the service is behind; retry after the Retry-After seconds"); break;
      case 500: res = problem(500, "internal", "internal error"); break;
      default: res = problem(status, status < 500 ? "malformed" : "internal", "the request could not be served");
    }
    metrics_.observe_request("unmatched", req.method, res.status, 0.0);
    return res;
  });
}

HttpResponse RestApi::serve(const Route& route, const HttpRequest& req) {
  const auto t0 = std::chrono::steady_clock::now();
  HttpResponse res;
  std::optional<Principal> principal;
  std::optional<ApiProblem> refused =
      AccessPolicy::key_in_url([&](const std::string& name) { return req.query_value(name).has_value(); });
  if (!refused && route.access != Access::public_) {
    refused = policy_.authenticate_header(req.header("authorization"), req.remote_addr, principal);
    if (!refused) refused = policy_.take_token(*principal);
    if (!refused)
      refused = AccessPolicy::require(*principal, route.access,
                                      (principal->is("admin") || principal->is("operator") ? "an " : "a ") +
                                          principal->role + " key may not " + req.method + " " + route.pattern);
  }
  if (refused)
    res = problem(*refused);
  else
    res = (this->*route.handler)(req, principal ? &*principal : nullptr);
  const double duration_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  metrics_.observe_request(route.pattern, req.method, res.status, duration_s);
  if (options_.log_requests)
    // Every request at debug; refusals and requests slower than kSlowRequest_s at info, so that a
    // running service's log shows what needs a look (a busy service serves thousands a second).
    log_event(res.status >= 500                                  ? "error"
              : res.status >= 400 || duration_s > kSlowRequest_s ? "info"
                                                                 : "debug",
              "http_request",
              {LogField::str("method", req.method), LogField::str("route", route.pattern),
               LogField::str("path", loggable_path(req.path)), LogField::num("status", res.status),
               LogField::num("duration_ms", std::round(duration_s * 1e6) / 1e3),
               LogField::str("key_id", principal ? principal->key_id : ""), LogField::str("remote", req.remote_addr)});
  return res;
}

HttpResponse RestApi::livez(const HttpRequest&, const Principal*) { return json_response(200, "{\"status\":\"ok\"}"); }

HttpResponse RestApi::readyz(const HttpRequest&, const Principal*) {
  const bool db = storage_.ping();
  // A cluster's node whose liveness in the store is lost (reconnecting) is not ready: the other
  // nodes may take its sessions, and HAProxy's health check moves its traffic to them meanwhile.
  const bool alive = storage_.node_liveness().held;
  const std::string prefilter = sessions_.rules().active().prefilter->name();
  // Public: the reason itself (rule names, versions) is for the log (rules_restore_failed,
  // rules_reverted) only.
  const std::string rules = sessions_.rules().fallback_reason().empty()
                                ? std::string("{\"status\":\"ok\"}")
                                : std::string(
                                      "{\"status\":\"fallback\",\"reason\":\"the activated rule base failed "
                                      "its check at start or at run time; the configured one runs (see the "
                                      "log)\"}");
  const bool ready = db && alive;
  const std::string body = std::string("{\"status\":\"") + (ready ? "ready" : "not_ready") + "\",\"database\":\"" +
                           (db ? "ok" : "unreachable") + "\",\"node_liveness\":\"" + (alive ? "held" : "reconnecting") +
                           "\",\"schema_version\":" + std::to_string(db ? storage_.schema_version() : 0) +
                           ",\"prefilter\":\"" + prefilter + "\",\"rules\":" + rules + "}";
  if (!ready) return HttpResponse{503, "application/json", body, {}};
  return json_response(200, body);
}

HttpResponse RestApi::metrics(const HttpRequest&, const Principal*) {
  return HttpResponse{200, "text/plain; version=0.0.4", metrics_.render(), {}};
}

std::optional<SessionRecord> RestApi::visible_session(const HttpRequest& req, const Principal& p, bool write,
                                                      HttpResponse& out, bool open_only) {
  const std::string& id = req.params.at("id");
  std::optional<SessionRecord> rec;
  if (open_only) {
    if (const auto owner = sessions_.open_session_owner(id)) {
      rec = SessionRecord{};
      rec->id = id;
      rec->user = owner->first;
      rec->org = owner->second;
      rec->state = "open";
    }
  }
  if (!rec) rec = storage_.session(id);
  if (!rec) {
    out = problem(404, "session_not_found", "no session " + id);
    return std::nullopt;
  }
  if (auto refused = AccessPolicy::may_use_session(p, *rec, write)) {
    out = problem(*refused);
    return std::nullopt;
  }
  return rec;
}

HttpResponse RestApi::open_session(const HttpRequest& req, const Principal* p) {
  if (!is_json(req)) return problem(415, "unsupported_media_type", "POST /v1/sessions takes application/json");
  SessionSetup setup;
  if (auto e = decode_session_setup(req.body, setup)) return decode_problem(*e);
  if (setup.building)  // only the server fills the snapshot
    return problem(400, "malformed", "building is filled by the server; give building_id",
                   {{"building", "unknown field"}});
  std::string org = p->org;  // the building's organisation when opened in one
  if (!setup.building_id.empty()) {
    auto building = storage_.building(setup.building_id);
    if (building && !p->is("admin") && building->org != p->org) building.reset();  // another's: unknown
    if (!building)
      return problem(422, "building_not_found", "no building " + setup.building_id,
                     {{"building_id", "unknown building"}});
    BuildingSnapshot snapshot;
    if (!building_snapshot(*building, storage_.active_characteristic(building->id), snapshot))
      return problem(500, "internal", "the stored characteristic of building " + building->id + " does not decode");
    setup.building = std::move(snapshot);
    org = building->org;
  }
  std::string user = p->user;
  if (!setup.user.empty() && setup.user != p->user) {
    if (!p->is("admin")) return problem(403, "forbidden_user", "a device key opens sessions for its own user only");
    user = setup.user;
  }
  std::string error;
  auto rec = sessions_.open(setup, user, p->key_id, error, org);
  if (!rec) return problem(503, "storage_unavailable", error);
  log_event("info", "session_open",
            {LogField::str("session_id", rec->id), LogField::str("key_id", p->key_id),
             LogField::str("motion_model", rec->motion_model)});
  HttpResponse res = json_response(201, encode_session(*rec));
  res.headers.emplace_back("Location", "/v1/sessions/" + rec->id);
  return res;
}

HttpResponse RestApi::list_sessions(const HttpRequest& req, const Principal* p) {
  long long limit = 100;
  if (!query_integer(req, "limit", 1, 1000, limit))
    return problem(422, "out_of_range", "limit must be an integer 1..1000", {{"limit", "must be within [1, 1000]"}});
  const std::string state = req.query_value("state").value_or("");
  if (!state.empty() && state != "open" && state != "closed")
    return problem(422, "out_of_range", "state must be open or closed", {{"state", "must be open or closed"}});
  // An operator lists its organisation's sessions; an admin every organisation's, or one with ?org=.
  const std::string org = p->is("admin") ? req.query_value("org").value_or("") : p->org;
  auto items = storage_.sessions(req.query_value("user").value_or(""), state, req.query_value("cursor").value_or(""),
                                 static_cast<int>(limit), org);
  const std::string next = static_cast<long long>(items.size()) == limit ? items.back().id : "";
  return json_response(200, encode_session_list(items, next));
}

HttpResponse RestApi::get_session(const HttpRequest& req, const Principal* p) {
  HttpResponse out;
  auto rec = visible_session(req, *p, false, out);
  if (!rec) return out;
  return json_response(200, encode_session(*rec));
}

HttpResponse RestApi::close_session(const HttpRequest& req, const Principal* p) {
  HttpResponse out;
  auto rec = visible_session(req, *p, true, out);
  if (!rec) return out;
  if (rec->state != "open") return problem(409, "session_closed", "session " + rec->id + " is already closed");
  std::string error;
  bool moving = false;
  if (!sessions_.close(rec->id, p->is("admin") && rec->user != p->user ? "admin" : "client", error, &moving))
    return moving ? problem(ApiProblem{503, "session_moving", error, "", kNotOwnerRetryAfter_s})
                  : problem(409, "session_closed", error);
  log_event("info", "session_close", {LogField::str("session_id", rec->id), LogField::str("key_id", p->key_id)});
  return json_response(200, encode_session(*storage_.session(rec->id)));
}

HttpResponse RestApi::delete_session_data(const HttpRequest& req, const Principal* p) {
  HttpResponse out;
  auto rec = visible_session(req, *p, true, out);
  if (!rec) return out;
  sessions_.forget(rec->id, "deleted");
  WriteBatch b;
  b.delete_sessions.push_back(rec->id);
  sessions_.notify_session_deleted(b, rec->id, "deleted");  // a cluster: its node forgets it at once
  if (std::string e = storage_.write(std::move(b)); !e.empty()) return problem(503, "storage_unavailable", e);
  log_event("info", "session_delete", {LogField::str("session_id", rec->id), LogField::str("key_id", p->key_id)});
  return HttpResponse{204, "", "", {}};
}

HttpResponse RestApi::post_epochs(const HttpRequest& req, const Principal* p) {
  const std::string type = media_type(req);
  if (type != "application/json" && type != "application/x-ndjson" && type != "application/jsonl")
    return problem(415, "unsupported_media_type",
                   "epochs come as application/json (an array) or application/x-ndjson (JSON lines)");
  HttpResponse out;
  auto rec = visible_session(req, *p, true, out, true);
  if (!rec) return out;
  if (rec->state != "open") return problem(409, "session_closed", "session " + rec->id + " is closed");
  bool explain = false;
  if (!query_boolean(req, "explain", explain)) return boolean_problem("explain");
  // application/json is an array of epochs, JSON lines have their own media type: a lone object
  // is refused rather than read as a batch of one.
  if (type == "application/json") {
    const std::size_t first = req.body.find_first_not_of(" \t\r\n");
    if (first != std::string::npos && req.body[first] != '[')
      return problem(400, "malformed", "application/json takes an array of epochs (one epoch: [{...}])",
                     {{"", "must be an array"}});
  }
  std::vector<engine::Epoch> decoded;
  std::vector<std::string> raws;
  if (auto e = decode_epochs(req.body, decoded, &raws)) return decode_problem(*e);
  if (decoded.size() > options_.max_batch_epochs)
    return problem(413, "batch_too_large",
                   "a batch holds at most " + std::to_string(options_.max_batch_epochs) + " epochs (got " +
                       std::to_string(decoded.size()) + ")");
  std::vector<EpochInput> inputs(decoded.size());
  for (std::size_t i = 0; i < decoded.size(); ++i) inputs[i] = EpochInput{std::move(decoded[i]), std::move(raws[i])};
  SubmitResult r = sessions_.submit(rec->id, inputs, explain);
  if (auto refused = submit_problem(r)) return problem(*refused);
  metrics_.add_epochs_processed(r.processed);
  metrics_.add_epochs_replayed(r.replayed);
  return json_response(200, encode_estimate_batch(rec->id, r.estimates, r.processed, r.replayed));
}

HttpResponse RestApi::get_track(const HttpRequest& req, const Principal* p) {
  HttpResponse out;
  auto rec = visible_session(req, *p, false, out);
  if (!rec) return out;
  std::optional<double> from, to;
  if (!query_number(req, "from", from))
    return problem(400, "malformed", "from must be a number (t_s)", {{"from", "must be a number"}});
  if (!query_number(req, "to", to))
    return problem(400, "malformed", "to must be a number (t_s)", {{"to", "must be a number"}});
  long long limit = 1000, cursor = 0;
  if (!query_integer(req, "limit", 1, 10000, limit))
    return problem(422, "out_of_range", "limit must be an integer 1..10000", {{"limit", "must be within [1, 10000]"}});
  if (!query_integer(req, "cursor", 0, (1LL << 62), cursor))
    return problem(400, "malformed", "cursor is not one this server gave", {{"cursor", "invalid"}});
  const std::string format = req.query_value("format").value_or("json");
  bool explain = false, raw = false, smooth = false;
  for (auto [name, flag] : {std::pair{"explain", &explain}, {"raw", &raw}, {"smoothed", &smooth}})
    if (!query_boolean(req, name, *flag)) return boolean_problem(name);
  raw = raw && format == "json";  // + the stored epoch as "epoch"
  // The smoothed estimates are written without an explanation: nothing to cut, and taken over.
  auto to_items = [&](std::vector<EpochRecord>& epochs, std::vector<TrackItem>& items) {
    for (auto& e : epochs) {
      std::string estimate = smooth    ? std::move(e.estimate_json)
                             : explain ? e.estimate_json
                                       : strip_explanation(e.estimate_json);
      if (raw && estimate.size() > 2 && estimate.front() == '{' && json_is_object(e.raw_json))
        estimate = "{\"epoch\":" + e.raw_json + "," + estimate.substr(1);
      items.push_back(TrackItem{e.n, e.seq, std::move(estimate)});
    }
  };
  if (format != "json" && format != "geojson" && format != "gpx" && format != "csv")
    return problem(422, "out_of_range", "format must be json, geojson, gpx or csv", {{"format", "unknown format"}});
  // ?smoothed=true: the RTS-smoothed track, recomputed from the stored epochs.
  std::optional<std::vector<EpochRecord>> smoothed;
  // Held until the answer is made: the smoothed records and the answer made of them.
  std::optional<SessionManager::SmoothingPlace> place;
  if (smooth) {
    std::optional<SessionManager::SmoothingPlace> taken = sessions_.take_smoothing_place();
    if (!taken)  // no replay ran: only the request's own token is spent
      return problem(ApiProblem{503, "busy",
                                std::to_string(SessionManager::kSmoothedTracksAtOnce) +
                                    " smoothed tracks are being computed; try again in a second",
                                "", kSmoothedTrackRetryAfter_s});
    place.emplace(std::move(*taken));
    std::string error;
    smoothed = sessions_.smoothed_track(*rec, *place, error);
    if (!smoothed) {
      // Deleted while its epochs were read (a storage that answers, and no such session): the
      // answer a later request gets.
      HttpResponse gone;
      if (storage_.ping() && !visible_session(req, *p, false, gone)) return gone;
      return problem(500, "internal", error);
    }
    // The whole session ran through the engine again: the key pays for it (its bucket may go into
    // debt, and its next requests wait), beside the pages or export read below.
    policy_.charge(*p, static_cast<double>(smoothed->size()) / kReplayedEpochsPerToken);
  }
  auto stored = [&](std::int64_t after, std::int64_t max) {
    if (!smoothed) return storage_.epochs(rec->id, after, from, to, max);
    std::vector<EpochRecord> page;
    for (EpochRecord& e : *smoothed) {  // each in one page at most (n > after): taken over
      if (e.n <= after || (from && e.t_s < *from) || (to && e.t_s > *to)) continue;
      page.push_back(std::move(e));
      if (static_cast<std::int64_t>(page.size()) == max) break;
    }
    return page;
  };
  const auto pay_for = [&](std::size_t epochs_read) {  // beyond the request's own token
    if (!smoothed) policy_.charge(*p, std::max(0.0, static_cast<double>(epochs_read) / kStoredEpochsPerToken - 1));
  };
  if (format == "json") {
    auto epochs = stored(cursor, limit);
    pay_for(epochs.size());
    std::vector<TrackItem> items;
    to_items(epochs, items);
    const std::string next =
        static_cast<long long>(epochs.size()) == limit ? std::to_string(epochs.back().n) : std::string();
    return json_response(200, encode_track_page(rec->id, items, next));
  }
  std::vector<TrackItem> items;  // exports: the whole range
  for (std::int64_t after = cursor;;) {
    auto page = stored(after, 5000);
    if (page.empty()) break;
    after = page.back().n;
    to_items(page, items);
  }
  pay_for(items.size());
  if (format == "geojson") return HttpResponse{200, "application/geo+json", export_geojson(*rec, items), {}};
  if (format == "gpx") return HttpResponse{200, "application/gpx+xml", export_gpx(*rec, items), {}};
  return HttpResponse{200, "text/csv", export_csv(*rec, items), {}};
}

HttpResponse RestApi::create_key(const HttpRequest& req, const Principal* p) {
  if (!is_json(req)) return problem(415, "unsupported_media_type", "POST /v1/keys takes application/json");
  std::string role, user, label, org = "default";
  if (auto e = decode_key_request(req.body, role, user, label, org)) return decode_problem(*e);
  NewKey k = make_key(role, user, label, org);
  WriteBatch b;
  b.insert_keys.push_back(k.record);
  if (std::string e = storage_.write(std::move(b)); !e.empty()) return problem(503, "storage_unavailable", e);
  log_event("info", "key_create",
            {LogField::str("new_key_id", k.record.id), LogField::str("role", role), LogField::str("org", org),
             LogField::str("key_id", p->key_id)});
  HttpResponse res = json_response(201, encode_key(k.record, k.secret));
  res.headers.emplace_back("Location", "/v1/keys/" + k.record.id);
  return res;
}

HttpResponse RestApi::list_keys(const HttpRequest&, const Principal*) {
  return json_response(200, encode_key_list(storage_.keys()));
}

HttpResponse RestApi::revoke_key(const HttpRequest& req, const Principal* p) {
  const std::string& id = req.params.at("id");
  bool found = false, revoked = false;
  for (const auto& k : storage_.keys())
    if (k.id == id) found = true, revoked = k.revoked_unix_s.has_value();
  if (!found) return problem(404, "key_not_found", "no key " + id);
  if (revoked) return problem(409, "key_revoked", "key " + id + " is already revoked");
  WriteBatch b;
  b.revoke_keys.push_back({id, unix_now_s()});
  if (std::string e = storage_.write(std::move(b)); !e.empty()) return problem(503, "storage_unavailable", e);
  log_event("info", "key_revoke", {LogField::str("revoked_key_id", id), LogField::str("key_id", p->key_id)});
  return HttpResponse{204, "", "", {}};
}

HttpResponse RestApi::erase_user(const HttpRequest& req, const Principal* p) {
  const std::string& user = req.params.at("user");
  if (user.empty() || user.size() > 128)
    return problem(422, "out_of_range", "a user name has 1..128 characters", {{"user", "must have 1..128 characters"}});
  if (user == p->user)
    return problem(409, "erase_self", "an admin key cannot erase its own user; use another admin's key");
  // The user's open sessions leave memory first (an epoch in flight finishes before), so that no
  // epoch is stored after the erasure; their subscribers are told. A session opened meanwhile is
  // forgotten after the erasure.
  std::size_t open_closed = sessions_.forget_user(user, "erased").size();
  WriteBatch b;
  auto counts = std::make_shared<EraseCounts>();
  b.erase_users.push_back({user, counts});
  sessions_.notify_user_erased(b, user);  // a cluster: every node forgets the user's open sessions at once
  if (std::string e = storage_.write(std::move(b)); !e.empty()) return problem(503, "storage_unavailable", e);
  open_closed += sessions_.forget_user(user, "erased").size();
  // The log keeps the counts, not the erased user's name.
  log_event("info", "user_erase",
            {LogField::num("sessions", static_cast<double>(counts->sessions)),
             LogField::num("epochs", static_cast<double>(counts->epochs)),
             LogField::num("keys", static_cast<double>(counts->keys)), LogField::str("key_id", p->key_id)});
  if (counts->sessions == 0 && counts->keys == 0)
    return problem(404, "user_not_found", "nothing stored of user " + user);
  return json_response(200, encode_erasure(user, *counts, static_cast<std::int64_t>(open_closed)));
}

HttpResponse RestApi::create_pairing_code(const HttpRequest& req, const Principal* p) {
  if (!is_json(req)) return problem(415, "unsupported_media_type", "POST /v1/pairing-codes takes application/json");
  PairingCodeRecord r;
  if (auto e = decode_pairing_code_request(req.body, r.user, r.label)) return decode_problem(*e);
  // An operator only reads sessions: a device key of an existing user would let it write to that
  // user's sessions. So operators pair phones of new users only; an admin pairs anyone.
  if (!p->is("admin") && storage_.user_known(r.user))
    return problem(
        409, "user_exists",
        "user " + r.user + " already has keys or sessions: only an admin pairs a phone for an existing user");
  const std::string code = make_pairing_code();
  r.id = "pc_" + to_hex(random_bytes(8));
  r.code_hash_hex = pairing_code_hash(normalise_pairing_code(code));
  r.created_by_key_id = p->key_id;
  r.created_unix_s = unix_now_s();
  r.expires_unix_s = r.created_unix_s + options_.pairing_code_ttl_s;
  WriteBatch b;
  b.insert_pairing_codes.push_back(r);
  if (std::string e = storage_.write(std::move(b)); !e.empty()) return problem(503, "storage_unavailable", e);
  log_event(
      "info", "pairing_code_create",
      {LogField::str("pairing_code_id", r.id), LogField::str("user", r.user), LogField::str("key_id", p->key_id)});
  HttpResponse res = json_response(201, encode_pairing_code(r, code));
  res.headers.emplace_back("Cache-Control", "no-store");
  return res;
}

HttpResponse RestApi::claim_pairing_code(const HttpRequest& req, const Principal*) {
  // Every wrong code counts as a failed authentication of the address, which is refused with 429
  // before any code is looked up once it has failed too often: a 60-bit code cannot be guessed.
  if (auto refused = policy_.failures_exceeded(req.remote_addr)) return problem(*refused);
  if (!is_json(req))
    return problem(415, "unsupported_media_type", "POST /v1/pairing-codes/claim takes application/json");
  std::string presented;
  if (auto e = decode_pairing_claim(req.body, presented)) return decode_problem(*e);
  const ApiProblem invalid{401, "invalid_pairing_code", "the pairing code is unknown, expired or already used", "",
                           std::nullopt};
  const std::string normalised = normalise_pairing_code(presented);
  const std::string hash = normalised.empty() ? "" : pairing_code_hash(normalised);
  const double now_s = unix_now_s();
  const auto rec = hash.empty() ? std::nullopt : storage_.pairing_code(hash);
  if (!rec || rec->claimed_unix_s || rec->expires_unix_s <= now_s)
    return problem(policy_.failed(req.remote_addr, invalid));
  // The device key belongs to the organisation of the key that made the code; a code whose maker
  // has been revoked or erased since is no longer good.
  const auto maker = storage_.key_by_id(rec->created_by_key_id);
  if (!maker || maker->revoked_unix_s) return problem(policy_.failed(req.remote_addr, invalid));
  // An operator's code is for a new user: one that has a key or a session by now is no longer new.
  if (maker->role != "admin" && storage_.user_known(rec->user))
    return problem(policy_.failed(req.remote_addr, invalid));
  NewKey k = make_key("device", rec->user, rec->label.empty() ? "paired phone" : rec->label, maker->org);
  WriteBatch b;
  b.claim_pairing_code = WriteBatch::ClaimPairingCode{hash, now_s, k.record.id};
  b.insert_keys.push_back(k.record);
  if (std::string e = storage_.write(std::move(b)); !e.empty()) {
    if (e == kPairingCodeNotClaimable)
      return problem(policy_.failed(req.remote_addr, invalid));  // a concurrent claim won
    return problem(503, "storage_unavailable", e);
  }
  log_event("info", "pairing_code_claim",  // the key's id only, never its text
            {LogField::str("pairing_code_id", rec->id), LogField::str("new_key_id", k.record.id),
             LogField::str("user", rec->user), LogField::str("remote", req.remote_addr)});
  HttpResponse res = json_response(201, encode_key(k.record, k.secret));
  res.headers.emplace_back("Cache-Control", "no-store");
  return res;
}

HttpResponse RestApi::create_building(const HttpRequest& req, const Principal* p) {
  if (!is_json(req)) return problem(415, "unsupported_media_type", "POST /v1/buildings takes application/json");
  BuildingRecord b;
  if (auto e = decode_building_request(req.body, b)) return decode_problem(*e);
  b.id = "b_" + to_hex(random_bytes(8));
  b.created_unix_s = unix_now_s();
  WriteBatch batch;
  batch.insert_buildings.push_back(b);
  if (std::string e = storage_.write(std::move(batch)); !e.empty()) return problem(503, "storage_unavailable", e);
  log_event("info", "building_create", {LogField::str("building_id", b.id), LogField::str("key_id", p->key_id)});
  HttpResponse res = json_response(201, encode_building(b, std::nullopt));
  res.headers.emplace_back("Location", "/v1/buildings/" + b.id);
  return res;
}

HttpResponse RestApi::list_buildings(const HttpRequest&, const Principal* p) {
  std::vector<BuildingRecord> items = storage_.buildings();
  if (!p->is("admin"))  // another organisation's buildings are not listed
    std::erase_if(items, [&](const BuildingRecord& b) { return b.org != p->org; });
  return json_response(200, encode_building_list(items));
}

std::optional<BuildingRecord> RestApi::visible_building(const std::string& id, const Principal& p) {
  auto b = storage_.building(id);
  if (b && !p.is("admin") && b->org != p.org) return std::nullopt;  // another organisation's: as unknown
  return b;
}

HttpResponse RestApi::get_building(const HttpRequest& req, const Principal* p) {
  const std::string& id = req.params.at("id");
  auto b = visible_building(id, *p);
  if (!b) return problem(404, "building_not_found", "no building " + id);
  const auto active = storage_.active_characteristic(id);
  std::map<std::string, std::string> campaigns;
  if (active)
    if (auto c = storage_.campaign(active->campaign_id)) campaigns[c->id] = c->readings_json;
  return json_response(200, encode_building(*b, active, campaigns));
}

HttpResponse RestApi::post_calibration(const HttpRequest& req, const Principal* p) {
  if (!is_json(req))
    return problem(415, "unsupported_media_type", "POST /v1/buildings/{id}/calibrations takes application/json");
  const std::string& id = req.params.at("id");
  auto b = storage_.building(id);
  if (!b) return problem(404, "building_not_found", "no building " + id);
  std::vector<engine::CalibrationReading> readings;
  engine::CharacteristicOptions fit_options;
  std::string readings_json;
  if (auto e = decode_calibration_request(req.body, *b, readings, fit_options, readings_json))
    return decode_problem(*e);
  const engine::CharacteristicResult fit =
      engine::fit_characteristic(std::span<const engine::CalibrationReading>(readings), fit_options);
  if (!fit.ok())  // nothing is stored: the previous characteristic stays active
    return problem(422, engine::to_string(fit.error), fit.message);
  CampaignRecord campaign{"cal_" + to_hex(random_bytes(8)), b->id, unix_now_s(), std::move(readings_json)};
  CharacteristicRecord c = characteristic_record(fit.fit.characteristic);
  c.id = "ch_" + to_hex(random_bytes(8));
  c.building_id = b->id;
  c.campaign_id = campaign.id;
  c.created_unix_s = campaign.created_unix_s;
  c.active = true;
  WriteBatch batch;
  batch.insert_campaigns.push_back(std::move(campaign));
  batch.insert_characteristics.push_back(c);
  if (std::string e = storage_.write(std::move(batch)); !e.empty()) return problem(503, "storage_unavailable", e);
  log_event("info", "building_calibrate",
            {LogField::str("building_id", b->id), LogField::str("characteristic_id", c.id),
             LogField::str("model", c.model), LogField::str("key_id", p->key_id)});
  HttpResponse res = json_response(201, encode_characteristic(c));
  res.headers.emplace_back("Location", "/v1/buildings/" + b->id + "/characteristics");
  return res;
}

HttpResponse RestApi::list_characteristics(const HttpRequest& req, const Principal* p) {
  const std::string& id = req.params.at("id");
  if (!visible_building(id, *p)) return problem(404, "building_not_found", "no building " + id);
  const auto items = storage_.characteristics(id);
  std::map<std::string, std::string> campaigns;  // the readings each fit came from
  for (const auto& item : items)
    if (auto c = storage_.campaign(item.campaign_id)) campaigns[c->id] = c->readings_json;
  return json_response(200, encode_characteristic_list(id, items, campaigns));
}

namespace {

HttpResponse candidate_response(const RuleCandidateResult& r, bool activating) {
  using S = RuleCandidateResult::Status;
  switch (r.status) {
    case S::checked: return json_response(200, encode_rule_candidate(r));
    case S::activated: return json_response(201, encode_rule_candidate(r));
    case S::unchanged: return json_response(200, encode_rule_candidate(r));
    case S::invalid:
      return HttpResponse{
          422, "application/problem+json", encode_rule_problem(422, "rule_base_invalid", title_of(422), r), {}};
    case S::failed_check:
      if (!activating) return json_response(200, encode_rule_candidate(r));
      return HttpResponse{
          422, "application/problem+json", encode_rule_problem(422, "rule_check_failed", title_of(422), r), {}};
    case S::not_swappable:
      return HttpResponse{
          409, "application/problem+json", encode_rule_problem(409, "rules_not_swappable", title_of(409), r), {}};
    case S::storage_error: break;
  }
  return problem(503, "storage_unavailable", r.detail);
}

}  // namespace

HttpResponse RestApi::get_rules(const HttpRequest&, const Principal*) {
  RuleBases& rules = sessions_.rules();
  const ActiveRuleBase active = rules.active();
  const std::string name = active.version == "pass-through" ? "pass-through" : "clips";
  return json_response(200, encode_rule_status(name, rules.swappable(), active.version, active.files, active.activation,
                                               rules.firings(active.version), storage_.rule_activations(20)));
}

HttpResponse RestApi::get_rule_version(const HttpRequest& req, const Principal*) {
  const std::string& version = req.params.at("version");
  const auto record = storage_.rule_base(version);
  if (!record) return problem(404, "not_found", "no rule base version " + version);
  return json_response(200, encode_rule_base(*record, sessions_.rules().active().version == version));
}

HttpResponse RestApi::check_rules(const HttpRequest& req, const Principal*) {
  if (!is_json(req)) return problem(415, "unsupported_media_type", "POST /v1/rules/check takes application/json");
  RuleBaseUpload upload;
  if (auto e = decode_rule_upload(req.body, upload)) return decode_problem(*e);
  return candidate_response(sessions_.rules().check(upload), false);
}

HttpResponse RestApi::post_rules(const HttpRequest& req, const Principal* p) {
  if (!is_json(req)) return problem(415, "unsupported_media_type", "POST /v1/rules takes application/json");
  RuleBaseUpload upload;
  if (auto e = decode_rule_upload(req.body, upload)) return decode_problem(*e);
  const RuleCandidateResult r = sessions_.rules().activate(upload, p->key_id);
  HttpResponse res = candidate_response(r, true);
  if (r.status == RuleCandidateResult::Status::activated)
    res.headers.emplace_back("Location", "/v1/rules/versions/" + r.version);
  return res;
}

}  // namespace wikaf::app
