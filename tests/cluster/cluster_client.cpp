// The cluster's client and checker (tests/cluster, docs/scaling.md).
//
// stream: opens N sessions through the front door (HAProxy) and streams them, half over HTTP
//   (POST /v1/sessions/{id}/epochs, batches) and half over the WebSocket (/v1/sessions/{id}/ws),
//   every epoch with its seq, at a given rate per session or at speed. Every acknowledgement goes
//   to OUT/acks.tsv (session, seq, answering node from Wikaf-Node, transport, the estimate). On a
//   503 or 429 (after its Retry-After), another 5xx, a closed connection or a timeout it sends again
//   only the epochs not acknowledged yet, with the same seq and the same text; an acknowledged seq
//   is never sent again.
// check: reads OUT/sessions.tsv and OUT/acks.tsv and verifies, through the front door and against
//   a fresh single node (SQLite): no seq acknowledged twice; every acknowledged epoch stored exactly
//   once (the session's stored seqs are 0..n-1, each once) with the acknowledged estimate; the
//   acknowledged estimates equal those of the same stored epochs run through the single node; the
//   smoothed tracks (GET .../track?smoothed=true) equal the single node's; with --min-moved N, at
//   least N sessions were acknowledged by more than one node (moved); with --min-returned N, at
//   least N sessions whose acknowledgements, in seq order, went from one node to another and later
//   back to the first (returned: a restarted or resumed node's sessions handed back to it).
//   Estimates are compared as parsed JSON dumped again, which keeps every number's bits.
// Exit status 0 only without a violation; 2 on a usage error.
//
// Usage: wikaf_cluster_client stream --url URL --admin-key K --out DIR [--sessions 300] [--seconds 60]
//          [--rate-hz 1] [--batch 5] [--keys-per 10] [--min-acked 1] [--ca PEM]
//        wikaf_cluster_client check --url URL --admin-key K --out DIR --single-url URL
//          --single-admin-key K [--ca PEM] [--threads 4] [--min-moved 0] [--min-returned 0]
// URL: http://HOST:PORT or https://HOST:PORT (with --ca, the certificate to trust).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/transport/http_client.hpp"
#include "server/transport/ws_client.hpp"
#include "tests/load/synthetic_epochs.hpp"

namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
using wikaf::app::HttpClientResponse;
using wikaf::load::epoch_json;

struct Endpoint {
  std::string host, ca;
  int port = 0;
  bool tls = false;

  /// http://HOST:PORT or https://HOST:PORT; false if it is neither.
  bool parse(const std::string& url) {
    const std::string plain = "http://", secure = "https://";
    std::string rest;
    if (url.rfind(plain, 0) == 0)
      rest = url.substr(plain.size());
    else if (url.rfind(secure, 0) == 0)
      rest = url.substr(secure.size()), tls = true;
    else
      return false;
    if (!rest.empty() && rest.back() == '/') rest.pop_back();
    const auto colon = rest.rfind(':');
    if (colon == std::string::npos) return false;
    host = rest.substr(0, colon);
    port = std::atoi(rest.c_str() + colon + 1);
    return !host.empty() && port > 0 && port < 65536;
  }
  HttpClientResponse call(const std::string& method, const std::string& path, const std::string& key,
                          const std::string& body = "", double timeout_s = 10.0) const {
    const std::vector<std::pair<std::string, std::string>> headers = {{"Authorization", "Bearer " + key}};
    return tls ? wikaf::app::https_call(host, port, ca, method, path, body, "application/json", headers, timeout_s)
               : wikaf::app::http_call(host, port, method, path, body, "application/json", headers, timeout_s);
  }
};

struct Options {
  std::string mode, url, admin_key, out, single_url, single_admin_key, ca;
  int sessions = 300, batch = 5, keys_per = 10, threads = 4;
  long long min_acked = 1;
  long long min_moved = 0;             ///< check: at least this many sessions acknowledged by more than one node
  long long min_returned = 0;          ///< check: at least this many sessions that went back to a node (returned)
  double seconds = 60, rate_hz = 1.0;  ///< rate_hz 0: at speed
};

/// One session of the run (sessions.tsv: index, id, transport, key).
struct SessionInfo {
  int k = 0;
  std::string id, transport, key;
};

/// Seconds to wait before sending again after a refusal: its Retry-After, else 1 s.
double retry_after_s(const HttpClientResponse& r) {
  const std::string v = r.header("Retry-After");
  const double s = v.empty() ? 1.0 : std::atof(v.c_str());
  return std::clamp(s, 0.1, 30.0);
}

void sleep_s(double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); }

class Recorder {
 public:
  explicit Recorder(const std::string& path) : out_(path, std::ios::trunc) {}
  bool ok() const { return static_cast<bool>(out_); }
  void ack(const SessionInfo& s, long long seq, const std::string& node, const json& estimate) {
    const std::string text = estimate.dump();
    std::lock_guard lock(mutex_);
    out_ << s.id << '\t' << seq << '\t' << (node.empty() ? "-" : node) << '\t' << s.transport << '\t' << text << '\n';
    ++acked_;
  }
  void error(const SessionInfo& s, const std::string& what) {
    std::lock_guard lock(mutex_);
    if (errors_++ < 10)
      std::fprintf(stderr, "cluster: session %s (%s): %s\n", s.id.c_str(), s.transport.c_str(),
                   what.substr(0, 300).c_str());
  }
  void retry() { ++retries_; }
  long long acked() const { return acked_; }
  long long errors() const { return errors_; }
  long long retries() const { return retries_; }
  void flush() {
    std::lock_guard lock(mutex_);
    out_.flush();
  }

 private:
  std::mutex mutex_;
  std::ofstream out_;
  std::atomic<long long> acked_{0}, errors_{0}, retries_{0};
};

/// When epoch seq of a session is due: at speed at once, else seq / rate after the start.
Clock::time_point due(const Options& o, Clock::time_point t0, long long seq) {
  if (o.rate_hz <= 0) return t0;
  return t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seq / o.rate_hz));
}

/// Streams one session over HTTP in batches until the deadline; returns the epochs acknowledged.
long long stream_http(const Options& o, const Endpoint& ep, const SessionInfo& s, Clock::time_point t0,
                      Clock::time_point end, Recorder& rec) {
  long long next = 0;  // the first seq not acknowledged
  while (Clock::now() < end) {
    const long long last = next + o.batch - 1;
    std::this_thread::sleep_until(std::min(due(o, t0, last), end));
    if (Clock::now() >= end) break;
    std::string body = "[";
    for (long long q = next; q <= last; ++q) body += (q > next ? "," : "") + epoch_json(s.k, q);
    body += "]";
    const auto r = ep.call("POST", "/v1/sessions/" + s.id + "/epochs", s.key, body);
    if (r.status == 200) {
      const json j = json::parse(r.body, nullptr, false);
      const json* estimates = j.is_object() && j.contains("estimates") ? &j["estimates"] : nullptr;
      if (!estimates || !estimates->is_array() || estimates->size() != static_cast<std::size_t>(o.batch)) {
        rec.error(s, "a 200 without one estimate per epoch: " + r.body);
        return next;
      }
      for (long long q = next; q <= last; ++q) rec.ack(s, q, r.header("Wikaf-Node"), (*estimates)[q - next]);
      next = last + 1;
    } else if (r.status == 503 || r.status == 429) {
      rec.retry();
      sleep_s(retry_after_s(r));
    } else if (r.status == 0 || r.status >= 500) {
      rec.retry();
      sleep_s(1.0);
    } else {
      rec.error(s, "HTTP " + std::to_string(r.status) + " " + r.body);
      return next;
    }
  }
  return next;
}

/// Connects and attaches one WebSocket; nullopt-like false with the delay before the next try.
bool ws_open(const Endpoint& ep, const SessionInfo& s, wikaf::app::WsClient& ws, double& wait_s, std::string& why) {
  std::string error, text;
  wait_s = 1.0;
  if (!ws.connect(ep.host, ep.port, "/v1/sessions/" + s.id + "/ws", s.key, error, ep.tls ? ep.ca : "")) {
    const std::string retry = ws.header("Retry-After");
    if (!retry.empty()) wait_s = std::clamp(std::atof(retry.c_str()), 0.1, 30.0);
    why = "upgrade " + std::to_string(ws.status()) + ": " + error;
    return false;
  }
  for (const char* expected : {"ready", "attached"}) {
    if (!ws.receive(text, 10.0, error)) return why = std::string("waiting for ") + expected + ": " + error, false;
    const json j = json::parse(text, nullptr, false);
    if (!j.is_object() || j.value("type", "") != expected)
      return why = "instead of " + std::string(expected) + ": " + text, false;
  }
  return true;
}

/// Streams one session over its WebSocket until the deadline; returns the epochs acknowledged.
long long stream_ws(const Options& o, const Endpoint& ep, const SessionInfo& s, Clock::time_point t0,
                    Clock::time_point end, Recorder& rec) {
  long long next = 0;
  while (Clock::now() < end) {
    wikaf::app::WsClient ws;
    double wait_s = 1.0;
    std::string why;
    if (!ws_open(ep, s, ws, wait_s, why)) {
      if (ws.status() != 0 && ws.status() != 503 && ws.status() < 500) return rec.error(s, why), next;
      rec.retry();
      sleep_s(wait_s);
      continue;
    }
    const std::string node = ws.header("Wikaf-Node");
    while (Clock::now() < end) {
      std::this_thread::sleep_until(std::min(due(o, t0, next), end));
      if (Clock::now() >= end) break;
      std::string error, text;
      if (!ws.send(epoch_json(s.k, next), error) || !ws.receive(text, 10.0, error)) {
        wait_s = 1.0;
        break;  // closed or timed out: reconnect, send the same seq again
      }
      const json j = json::parse(text, nullptr, false);
      const std::string type = j.is_object() ? j.value("type", "") : "";
      if (type == "estimate" && j.contains("estimate")) {
        rec.ack(s, next, node, j["estimate"]);
        ++next;
        continue;
      }
      const int status = type == "error" ? j.value("status", 0) : 0;
      if (status == 503 || status == 429) {
        wait_s = std::clamp(j.value("retry_after_s", 1.0), 0.1, 30.0);
        if (status == 503) break;  // another node owns it now: reconnect through the front door
        rec.retry();
        sleep_s(wait_s);
        continue;
      }
      rec.error(s, "unexpected message: " + text);
      return next;
    }
    if (Clock::now() >= end) break;
    rec.retry();
    sleep_s(wait_s);
  }
  return next;
}

/// Keys (keys_per sessions each) and sessions, alternately HTTP and WebSocket; empty on failure.
std::vector<SessionInfo> open_sessions(const Options& o, const Endpoint& ep) {
  std::vector<SessionInfo> out;
  std::string key;
  for (int k = 0; k < o.sessions; ++k) {
    if (k % o.keys_per == 0) {
      const auto r = ep.call("POST", "/v1/keys", o.admin_key,
                             json({{"role", "device"}, {"user", "walker" + std::to_string(k / o.keys_per)}}).dump());
      if (r.status != 201) {
        std::fprintf(stderr, "cluster: cannot create a key: %d %s %s\n", r.status, r.error.c_str(), r.body.c_str());
        return {};
      }
      key = json::parse(r.body).value("key", "");
    }
    auto r = ep.call("POST", "/v1/sessions", key, wikaf::load::kSessionSetupJson);
    for (int attempt = 0; attempt < 10 && (r.status == 0 || r.status >= 500); ++attempt) {
      sleep_s(retry_after_s(r));
      r = ep.call("POST", "/v1/sessions", key, wikaf::load::kSessionSetupJson);
    }
    if (r.status != 201) {
      std::fprintf(stderr, "cluster: cannot open session %d: %d %s %s\n", k, r.status, r.error.c_str(), r.body.c_str());
      return {};
    }
    out.push_back({k, json::parse(r.body).value("id", ""), k % 2 ? "ws" : "http", key});
  }
  return out;
}

int run_stream(const Options& o, const Endpoint& ep) {
  const std::vector<SessionInfo> sessions = open_sessions(o, ep);
  if (sessions.empty()) return 1;
  {
    std::ofstream list(o.out + "/sessions.tsv", std::ios::trunc);
    for (const auto& s : sessions) list << s.k << '\t' << s.id << '\t' << s.transport << '\t' << s.key << '\n';
    if (!list) return std::fprintf(stderr, "cluster: cannot write %s/sessions.tsv\n", o.out.c_str()), 1;
  }
  Recorder rec(o.out + "/acks.tsv");
  if (!rec.ok()) return std::fprintf(stderr, "cluster: cannot write %s/acks.tsv\n", o.out.c_str()), 1;
  std::printf("cluster: %d sessions opened; streaming for %.0f s at %s\n", o.sessions, o.seconds,
              o.rate_hz > 0 ? (std::to_string(o.rate_hz) + " Hz per session").c_str() : "speed");
  std::fflush(stdout);
  const auto t_start = Clock::now();
  const auto end = t_start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(o.seconds));
  std::vector<long long> acked(sessions.size(), 0);
  std::vector<std::thread> threads;
  for (std::size_t i = 0; i < sessions.size(); ++i) {
    threads.emplace_back([&, i] {
      // Spread the sessions' first epochs over one period.
      const double spread_s = o.rate_hz > 0 ? static_cast<double>(i % 100) / 100.0 / o.rate_hz : 0.0;
      const auto t0 = t_start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(spread_s));
      const SessionInfo& s = sessions[i];
      acked[i] = s.transport == "ws" ? stream_ws(o, ep, s, t0, end, rec) : stream_http(o, ep, s, t0, end, rec);
    });
  }
  for (auto& t : threads) t.join();
  rec.flush();
  long long fewest = acked.empty() ? 0 : *std::min_element(acked.begin(), acked.end());
  const double elapsed_s = std::chrono::duration<double>(Clock::now() - t_start).count();
  std::printf(
      "cluster stream: %zu sessions, %lld epochs acknowledged in %.1f s (%.0f/s), fewest in a session %lld, "
      "retries %lld, errors %lld\n",
      sessions.size(), rec.acked(), elapsed_s, static_cast<double>(rec.acked()) / elapsed_s, fewest, rec.retries(),
      rec.errors());
  const bool ok = rec.errors() == 0 && fewest >= o.min_acked;
  if (fewest < o.min_acked) std::printf("  FAIL: a session has fewer than %lld acknowledged epochs\n", o.min_acked);
  std::printf("  %s\n", ok ? "PASS" : "FAIL");
  return ok ? 0 : 1;
}

// ---- check ----

struct Ack {
  std::string node, transport, estimate;
};

/// Whether a session's acknowledgements, in seq order, went from a node to another and later back
/// to the first (acknowledgements without a node, "-", are left out).
bool returned_to_a_node(const std::map<long long, Ack>& acks) {
  std::vector<std::string> runs;  // the answering nodes in seq order, consecutive repeats folded
  for (const auto& [seq, ack] : acks)
    if (ack.node != "-" && (runs.empty() || runs.back() != ack.node)) runs.push_back(ack.node);
  for (std::size_t i = 0; i < runs.size(); ++i)
    if (std::find(runs.begin() + static_cast<std::ptrdiff_t>(i) + 2, runs.end(), runs[i]) != runs.end()) return true;
  return false;
}

struct Violations {
  std::mutex mutex;
  long long count = 0;
  void add(const std::string& what) {
    std::lock_guard lock(mutex);
    if (count++ < 20) std::printf("  VIOLATION: %s\n", what.c_str());
  }
};

/// Every item of a track (all pages); nullopt with error on a failed request.
std::optional<std::vector<json>> read_track(const Endpoint& ep, const std::string& key, const std::string& id,
                                            bool smoothed, std::string& error) {
  std::vector<json> items;
  std::string cursor;
  for (int page = 0; page < 10000; ++page) {
    std::string path = "/v1/sessions/" + id + "/track?limit=1000" + std::string(smoothed ? "&smoothed=true" : "");
    if (!cursor.empty()) path += "&cursor=" + cursor;
    HttpClientResponse r = ep.call("GET", path, key, "", 60.0);
    for (int attempt = 0; attempt < 10 && (r.status == 0 || r.status == 429 || r.status >= 500); ++attempt) {
      sleep_s(retry_after_s(r));
      r = ep.call("GET", path, key, "", 60.0);
    }
    if (r.status != 200) return error = "GET " + path + ": " + std::to_string(r.status) + " " + r.body, std::nullopt;
    const json j = json::parse(r.body, nullptr, false);
    if (!j.is_object() || !j.contains("items") || !j["items"].is_array())
      return error = "GET " + path + ": not a track page", std::nullopt;
    for (const auto& item : j["items"]) items.push_back(item);
    cursor = j.value("next_cursor", "");
    if (cursor.empty()) return items;
  }
  return error = "too many pages", std::nullopt;
}

/// The single node's estimates of epochs 0..n-1 of synthetic walker k in a new session; its id in id_out.
std::optional<std::vector<json>> run_single(const Endpoint& single, const std::string& key, int k, long long n,
                                            std::string& id_out, std::string& error) {
  const auto opened = single.call("POST", "/v1/sessions", key, wikaf::load::kSessionSetupJson);
  if (opened.status != 201) return error = "single node: open: " + opened.body, std::nullopt;
  id_out = json::parse(opened.body).value("id", "");
  std::vector<json> out;
  constexpr long long kBatch = 500;
  for (long long first = 0; first < n; first += kBatch) {
    std::string body = "[";
    for (long long q = first; q < std::min(n, first + kBatch); ++q) body += (q > first ? "," : "") + epoch_json(k, q);
    body += "]";
    const auto r = single.call("POST", "/v1/sessions/" + id_out + "/epochs", key, body, 60.0);
    const json j = json::parse(r.body, nullptr, false);
    if (r.status != 200 || !j.is_object() || !j.contains("estimates"))
      return error = "single node: epochs: " + std::to_string(r.status) + " " + r.body, std::nullopt;
    for (const auto& e : j["estimates"]) out.push_back(e);
  }
  return out;
}

/// A track item without what differs between two runs by design: nothing so far but the session.
std::string comparable(json item) {
  item.erase("session_id");
  return item.dump();
}

void check_session(const SessionInfo& s, const std::map<long long, Ack>& acks, const Endpoint& ep,
                   const Endpoint& single, const std::string& single_key, Violations& v, long long& stored_out) {
  std::string error;
  const auto stored = read_track(ep, s.key, s.id, false, error);
  if (!stored) return v.add(s.id + ": " + error);
  std::map<long long, std::vector<const json*>> by_seq;
  for (const auto& item : *stored) {
    if (!item.contains("seq") || !item["seq"].is_number_integer())
      return v.add(s.id + ": a stored estimate without seq");
    by_seq[item["seq"].get<long long>()].push_back(&item);
  }
  const long long n = static_cast<long long>(stored->size());
  stored_out = n;
  for (const auto& [seq, items] : by_seq)
    if (items.size() != 1)
      v.add(s.id + ": seq " + std::to_string(seq) + " stored " + std::to_string(items.size()) + " times");
  if (!by_seq.empty() &&
      (by_seq.begin()->first != 0 || by_seq.rbegin()->first != n - 1 || static_cast<long long>(by_seq.size()) != n))
    v.add(s.id + ": the stored seqs are not 0.." + std::to_string(n - 1));
  for (const auto& [seq, ack] : acks) {
    const auto it = by_seq.find(seq);
    if (it == by_seq.end()) {
      v.add(s.id + ": acknowledged seq " + std::to_string(seq) + " (by " + ack.node + ") is not stored");
    } else if (json::parse(ack.estimate).dump() != it->second.front()->dump()) {
      v.add(s.id + ": seq " + std::to_string(seq) + ": the stored estimate differs from the acknowledged one");
    }
  }
  std::string single_id;
  const auto expected = run_single(single, single_key, s.k, n, single_id, error);
  if (!expected) return v.add(s.id + ": " + error);
  for (const auto& [seq, ack] : acks)
    if (seq < n && json::parse(ack.estimate).dump() != (*expected)[static_cast<std::size_t>(seq)].dump())
      v.add(s.id + ": seq " + std::to_string(seq) + " acknowledged by " + ack.node + " differs from the single node's");
  const auto smoothed = read_track(ep, s.key, s.id, true, error);
  if (!smoothed) return v.add(s.id + ": smoothed: " + error);
  const auto single_smoothed = read_track(single, single_key, single_id, true, error);
  if (!single_smoothed) return v.add(s.id + ": single node smoothed: " + error);
  bool same = smoothed->size() == single_smoothed->size();
  for (std::size_t i = 0; same && i < smoothed->size(); ++i)
    same = comparable((*smoothed)[i]) == comparable((*single_smoothed)[i]);
  if (!same) v.add(s.id + ": the smoothed track differs from the single node's");
}

int run_check(const Options& o, const Endpoint& ep, const Endpoint& single) {
  std::vector<SessionInfo> sessions;
  {
    std::ifstream in(o.out + "/sessions.tsv");
    std::string line;
    while (std::getline(in, line)) {
      std::istringstream f(line);
      SessionInfo s;
      f >> s.k >> s.id >> s.transport >> s.key;
      if (!s.id.empty()) sessions.push_back(s);
    }
  }
  if (sessions.empty()) return std::fprintf(stderr, "cluster: no sessions in %s/sessions.tsv\n", o.out.c_str()), 1;
  Violations v;
  std::map<std::string, std::map<long long, Ack>> acks;
  std::map<std::string, long long> by_node;
  std::map<std::string, std::set<std::string>> nodes_of;  // by session: the nodes that acknowledged
  long long ack_lines = 0;
  {
    std::ifstream in(o.out + "/acks.tsv");
    std::string line;
    while (std::getline(in, line)) {
      std::vector<std::string> f;
      std::size_t start = 0;
      for (int i = 0; i < 4; ++i) {
        const auto tab = line.find('\t', start);
        if (tab == std::string::npos) break;
        f.push_back(line.substr(start, tab - start));
        start = tab + 1;
      }
      if (f.size() != 4) {
        v.add("a malformed line in acks.tsv");
        continue;
      }
      ++ack_lines;
      const long long seq = std::atoll(f[1].c_str());
      auto [it, fresh] = acks[f[0]].emplace(seq, Ack{f[2], f[3], line.substr(start)});
      if (!fresh) v.add(f[0] + ": seq " + f[1] + " acknowledged twice (by " + it->second.node + " and " + f[2] + ")");
      ++by_node[f[2]];
      nodes_of[f[0]].insert(f[2]);
    }
  }
  long long moved = 0;
  for (const auto& [id, nodes] : nodes_of) moved += nodes.size() > 1;
  if (moved < o.min_moved)
    v.add(std::to_string(moved) + " sessions continued on another node, fewer than " + std::to_string(o.min_moved));
  long long returned = 0;
  for (const auto& [id, by_seq] : acks) returned += returned_to_a_node(by_seq);
  if (returned < o.min_returned)
    v.add(std::to_string(returned) + " sessions went back to a node they had left, fewer than " +
          std::to_string(o.min_returned));
  // A single-node key for each user of the run (the single node has its own admin).
  std::map<std::string, std::string> single_keys;
  for (const auto& s : sessions) {
    if (single_keys.count(s.key)) continue;
    const auto r =
        single.call("POST", "/v1/keys", o.single_admin_key,
                    json({{"role", "device"}, {"user", "single" + std::to_string(single_keys.size())}}).dump());
    if (r.status != 201)
      return std::fprintf(stderr, "cluster: single node: cannot create a key: %s\n", r.body.c_str()), 1;
    single_keys[s.key] = json::parse(r.body).value("key", "");
  }
  std::atomic<std::size_t> next{0};
  std::atomic<long long> stored_total{0};
  std::vector<std::thread> workers;
  for (int t = 0; t < o.threads; ++t)
    workers.emplace_back([&] {
      for (std::size_t i = next++; i < sessions.size(); i = next++) {
        const auto& s = sessions[i];
        long long stored = 0;
        static const std::map<long long, Ack> kNone;
        const auto it = acks.find(s.id);
        check_session(s, it == acks.end() ? kNone : it->second, ep, single, single_keys.at(s.key), v, stored);
        stored_total += stored;
      }
    });
  for (auto& w : workers) w.join();
  std::printf("cluster check: %zu sessions, %lld acknowledgements, %lld epochs stored; by node:", sessions.size(),
              ack_lines, stored_total.load());
  for (const auto& [node, n] : by_node) std::printf(" %s %lld", node.c_str(), n);
  std::printf(
      "; %lld sessions acknowledged by more than one node, %lld went back to a node they had left\n  %s (%lld "
      "violations)\n",
      moved, returned, v.count == 0 ? "PASS" : "FAIL", v.count);
  return v.count == 0 ? 0 : 1;
}

int usage(const char* argv0) {
  std::fprintf(stderr,
               "usage: %s stream --url URL --admin-key K --out DIR [--sessions 300] [--seconds 60] [--rate-hz 1]\n"
               "          [--batch 5] [--keys-per 10] [--min-acked 1] [--ca PEM]\n"
               "       %s check --url URL --admin-key K --out DIR --single-url URL --single-admin-key K\n"
               "          [--ca PEM] [--threads 4] [--min-moved 0] [--min-returned 0]\n",
               argv0, argv0);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  if (argc < 2) return usage(argv[0]);
  o.mode = argv[1];
  for (int i = 2; i < argc; i += 2) {
    if (i + 1 >= argc) return usage(argv[0]);
    const std::string a = argv[i], v = argv[i + 1];
    if (a == "--url")
      o.url = v;
    else if (a == "--admin-key")
      o.admin_key = v;
    else if (a == "--out")
      o.out = v;
    else if (a == "--single-url")
      o.single_url = v;
    else if (a == "--single-admin-key")
      o.single_admin_key = v;
    else if (a == "--ca")
      o.ca = v;
    else if (a == "--sessions")
      o.sessions = std::atoi(v.c_str());
    else if (a == "--seconds")
      o.seconds = std::atof(v.c_str());
    else if (a == "--rate-hz")
      o.rate_hz = std::atof(v.c_str());
    else if (a == "--batch")
      o.batch = std::atoi(v.c_str());
    else if (a == "--keys-per")
      o.keys_per = std::atoi(v.c_str());
    else if (a == "--min-acked")
      o.min_acked = std::atoll(v.c_str());
    else if (a == "--threads")
      o.threads = std::atoi(v.c_str());
    else if (a == "--min-moved")
      o.min_moved = std::atoll(v.c_str());
    else if (a == "--min-returned")
      o.min_returned = std::atoll(v.c_str());
    else
      return std::fprintf(stderr, "cluster: unknown option %s\n", a.c_str()), usage(argv[0]);
  }
  Endpoint ep, single;
  if (!ep.parse(o.url) || o.admin_key.empty() || o.out.empty() || o.sessions < 1 || o.batch < 1 || o.keys_per < 1 ||
      o.threads < 1)
    return usage(argv[0]);
  ep.ca = single.ca = o.ca;
  if (o.mode == "stream") return run_stream(o, ep);
  if (o.mode == "check") {
    if (!single.parse(o.single_url) || o.single_admin_key.empty()) return usage(argv[0]);
    return run_check(o, ep, single);
  }
  return usage(argv[0]);
}
