// Session ownership in a cluster (SessionManager with node_id, on the PostgreSQL fixture's server):
// two nodes in one process, each with its own Storage (own connections, own advisory lock), bus and
// session manager, judging with the knowledge base. A session moves by handoff, by a crashed
// holder's end and by an expired lease; the fenced holder's late commit is refused; the estimates
// equal, byte for byte, those of one node that never moved the session; a node that comes back
// gets its sessions handed back. Also the live relay's batches.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <mutex>
#include <deque>
#include <set>
#include <thread>

#include "server/api/live_relay.hpp"
#include "server/app/cluster_bus.hpp"
#include "server/app/rule_bases.hpp"
#include "server/app/session_manager.hpp"
#include "server/codec/json_codec.hpp"
#include "tests/service/pg_test_db.hpp"
#include "tests/service/service_test_util.hpp"

namespace wikaf::app {
namespace {

using namespace std::chrono_literals;

std::vector<EpochInput> inputs_of(const std::vector<std::string>& texts, std::size_t from, std::size_t to) {
  std::vector<EpochInput> out;
  for (std::size_t i = from; i < to; ++i) {
    std::vector<engine::Epoch> e;
    EXPECT_FALSE(decode_epochs(texts.at(i), e));
    out.push_back(EpochInput{e.at(0), texts.at(i)});
  }
  return out;
}

/// One node: its storage, rule bases, session manager and (when joined) bus.
struct Node {
  std::unique_ptr<Storage> storage;
  std::unique_ptr<RuleBases> rules;
  std::unique_ptr<ClusterBus> bus;
  std::unique_ptr<SessionManager> sessions;
  std::atomic<int> moved{0};

  /// join: with a bus (handoffs, renewal); a node without one neither renews its leases nor
  /// answers handoff requests: a paused node, as seen from the others.
  Node(const std::string& url, const std::string& node_id, double lease_s, bool join, double handoff_wait_s = 2.0,
       double idle_timeout_s = 3600.0) {
    std::string error;
    storage = Storage::open({url, false, 64}, error);
    EXPECT_TRUE(storage) << error;
    if (!node_id.empty()) {
      EXPECT_TRUE(storage->register_node(node_id, error)) << error;
    }
    rules = RuleBases::open(*storage, "clips", "", error);
    EXPECT_TRUE(rules) << error;
    SessionManagerOptions o;
    o.node_id = node_id;
    o.lease_s = lease_s;
    o.handoff_wait_s = handoff_wait_s;
    o.handback_delay_s = 0.2;
    o.idle_timeout_s = idle_timeout_s;
    o.reap_interval_s = std::min(1.0, idle_timeout_s / 4);
    sessions = std::make_unique<SessionManager>(*storage, *rules, o);
    sessions->set_moved_listener([this](const std::string&) { ++moved; });
    if (join && !node_id.empty()) {
      bus = std::make_unique<ClusterBus>(*storage);
      sessions->join_cluster(*bus);
      bus->start();
    }
  }
  ~Node() {
    if (bus) bus->stop();
    sessions.reset();
    rules.reset();
    storage.reset();
  }
  SubmitResult submit(const std::string& id, const std::vector<std::string>& texts, std::size_t from, std::size_t to) {
    return sessions->submit(id, inputs_of(texts, from, to), false);
  }
};

class SessionOwnership : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string error;
    url_ = test_pg_database(::testing::UnitTest::GetInstance()->current_test_info()->name(), error);
    ASSERT_FALSE(url_.empty()) << "PostgreSQL: " << error;
    texts_ = walk_epochs_json(11);
    ASSERT_GE(texts_.size(), 120u);
  }
  /// Opens a session on node n (no lease is taken at open in a cluster).
  std::string open_on(Node& n, const std::string& user = "walker") {
    SessionSetup setup;
    setup.origin = small_walk_scenario().origin;
    std::string error;
    auto rec = n.sessions->open(setup, user, "k_test", error);
    EXPECT_TRUE(rec) << error;
    return rec ? rec->id : "";
  }
  /// The estimates of one node that runs the same epochs without a cluster (SQLite).
  std::vector<std::string> single_node(std::size_t count) {
    TempDir dir;
    Node one(dir.file("one.db"), "", 10, false);
    const std::string id = open_on(one);
    SubmitResult r = one.submit(id, texts_, 0, count);
    EXPECT_EQ(r.error, SubmitError::none) << r.detail;
    return r.estimates;
  }
  std::string url_;
  std::vector<std::string> texts_;
};

void append(std::vector<std::string>& to, const SubmitResult& r) {
  EXPECT_EQ(r.error, SubmitError::none) << r.detail;
  to.insert(to.end(), r.estimates.begin(), r.estimates.end());
}

TEST_F(SessionOwnership, MovesByHandoffBackAndForthWithEstimatesOfOneNode) {
  Node a(url_, "node-a", 10, true), b(url_, "node-b", 10, true);
  const std::string id = open_on(a);
  EXPECT_FALSE(a.storage->lease(id) && !a.storage->lease(id)->node_id.empty());  // none at open
  std::vector<std::string> got;
  append(got, a.submit(id, texts_, 0, 30));
  const auto first = a.storage->lease(id);
  ASSERT_TRUE(first);
  EXPECT_EQ(first->node_id, "node-a");
  append(got, b.submit(id, texts_, 30, 60));  // b asks a on the bus, a gives the session up
  const auto second = b.storage->lease(id);
  ASSERT_TRUE(second);
  EXPECT_EQ(second->node_id, "node-b");
  EXPECT_GT(second->token, first->token);
  append(got, a.submit(id, texts_, 60, 90));
  append(got, b.submit(id, texts_, 90, 120));
  EXPECT_EQ(got, single_node(120));  // the same bytes as a session that never moved
  EXPECT_GE(a.moved.load(), 2);      // its streams were told each time it gave the session up
  // Every epoch stored once, in order.
  const auto stored = a.storage->epochs(id, 0, std::nullopt, std::nullopt, 1000);
  ASSERT_EQ(stored.size(), 120u);
  for (std::size_t i = 0; i < stored.size(); ++i) EXPECT_EQ(stored[i].seq, static_cast<std::int64_t>(i));
}

TEST_F(SessionOwnership, APausedHoldersLateCommitIsRefusedAfterItsLeaseWasTaken) {
  // a holds the session with a 1 s lease that it does not renew and answers no handoff: paused.
  Node a(url_, "node-a", 1.0, false), b(url_, "node-b", 1.0, true, 3.0);
  const std::string id = open_on(a);
  std::vector<std::string> got;
  append(got, a.submit(id, texts_, 0, 40));
  const auto started = std::chrono::steady_clock::now();
  append(got, b.submit(id, texts_, 40, 80));                     // taken once a's lease has expired
  EXPECT_GE(std::chrono::steady_clock::now() - started, 500ms);  // not before: a is alive
  // a comes back and commits what it holds in memory: refused, nothing stored, not acknowledged.
  SubmitResult late = a.submit(id, texts_, 80, 81);
  EXPECT_EQ(late.error, SubmitError::not_owner) << late.detail;
  EXPECT_TRUE(late.estimates.empty());
  EXPECT_EQ(a.storage->epochs(id, 0, std::nullopt, std::nullopt, 1000).size(), 80u);
  // The session goes on at b; a resent epoch b stored is answered from storage, not run again.
  append(got, b.submit(id, texts_, 80, 100));
  SubmitResult again = b.submit(id, texts_, 99, 100);
  EXPECT_EQ(again.replayed, 1u);
  EXPECT_EQ(got, single_node(100));
}

TEST_F(SessionOwnership, ACrashedHoldersSessionIsTakenWithoutWaitingForItsLease) {
  auto a = std::make_unique<Node>(url_, "node-a", 60.0, false);
  Node b(url_, "node-b", 60.0, true, 5.0);
  const std::string id = open_on(*a);
  std::vector<std::string> got;
  append(got, a->submit(id, texts_, 0, 50));
  a.reset();  // its connections close: its advisory lock is free
  const auto started = std::chrono::steady_clock::now();
  append(got, b.submit(id, texts_, 50, 100));
  EXPECT_LT(std::chrono::steady_clock::now() - started, 3s);  // far below the 60 s lease
  EXPECT_EQ(got, single_node(100));
}

TEST_F(SessionOwnership, AHolderThatKeepsTheSessionGetsARetryableAnswer) {
  Node a(url_, "node-a", 60.0, false), b(url_, "node-b", 60.0, true, 0.3);
  const std::string id = open_on(a);
  ASSERT_EQ(a.submit(id, texts_, 0, 10).error, SubmitError::none);
  SubmitResult r = b.submit(id, texts_, 10, 20);
  EXPECT_EQ(r.error, SubmitError::not_owner);
  EXPECT_TRUE(r.estimates.empty());
  EXPECT_EQ(b.storage->epochs(id, 0, std::nullopt, std::nullopt, 100).size(), 10u);
  std::string error;
  bool moving = false;
  EXPECT_FALSE(b.sessions->close(id, "client", error, &moving));
  EXPECT_TRUE(moving) << error;
}

TEST_F(SessionOwnership, FewRequestsWaitForAHolderThatDoesNotAnswer) {
  // 20 requests at once for sessions of a paused holder: at most 8 wait the 2 s handoff wait,
  // the others are answered "retry" at once (their handler threads free for other work).
  Node a(url_, "node-a", 60.0, false), b(url_, "node-b", 60.0, true, 2.0);
  constexpr int kRequests = 20;
  // Sessions in 20 different take stripes (session_ownership.cpp: std::hash of the id modulo its
  // 64): a request whose session shares a waiter's stripe waits for that stripe, which random ids
  // do about 5 times in 20, and the count below would be chance.
  constexpr std::size_t kTakeStripes = 64;
  std::vector<std::string> ids;
  std::set<std::size_t> stripes;
  while (static_cast<int>(ids.size()) < kRequests) {
    const std::string id = open_on(a);
    if (!stripes.insert(std::hash<std::string>{}(id) % kTakeStripes).second) continue;
    ids.push_back(id);
    ASSERT_EQ(a.submit(ids.back(), texts_, 0, 1).error, SubmitError::none);
  }
  std::vector<double> took_s(kRequests, 0.0);
  std::vector<SubmitError> errors(kRequests, SubmitError::none);
  std::vector<std::thread> requests;
  for (int i = 0; i < kRequests; ++i)
    requests.emplace_back([&, i] {
      const auto start = std::chrono::steady_clock::now();
      errors[i] = b.submit(ids[i], texts_, 1, 2).error;
      took_s[i] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    });
  for (auto& t : requests) t.join();
  int at_once = 0, waited = 0;
  for (int i = 0; i < kRequests; ++i) {
    EXPECT_EQ(errors[i], SubmitError::not_owner);
    if (took_s[i] < 1.0) ++at_once;
    if (took_s[i] >= 1.5) ++waited;
  }
  EXPECT_GE(at_once, kRequests - 8 - 1);  // one to spare for a waiter counted late
  EXPECT_GE(waited, 1);                   // and some did wait, as a handoff from a live holder needs
}

TEST_F(SessionOwnership, ANodeThatComesBackGetsItsSessionsHandedBack) {
  Node a(url_, "node-a", 10, true), b(url_, "node-b", 10, true);
  const std::string id = open_on(a);
  ASSERT_EQ(a.submit(id, texts_, 0, 10).error, SubmitError::none);
  ASSERT_EQ(b.submit(id, texts_, 10, 20).error, SubmitError::none);  // b took it from a
  const int moved_before = b.moved.load();
  ASSERT_EQ(a.bus->send(kChannelNodes, "up node-a"), "");
  for (int i = 0; i < 100 && b.moved.load() == moved_before; ++i) std::this_thread::sleep_for(20ms);
  EXPECT_GT(b.moved.load(), moved_before);  // given back after handback_delay_s
  const auto lease = b.storage->lease(id);
  ASSERT_TRUE(lease);
  EXPECT_EQ(lease->node_id, "");  // released: the next request takes it where the hash sends it
  ASSERT_EQ(a.submit(id, texts_, 20, 30).error, SubmitError::none);
  EXPECT_EQ(a.storage->lease(id)->node_id, "node-a");
}

/// Waits up to limit for pred; whether it held.
template <class Pred>
bool wait_for(Pred pred, std::chrono::milliseconds limit) {
  const auto until = std::chrono::steady_clock::now() + limit;
  while (!pred()) {
    if (std::chrono::steady_clock::now() >= until) return false;
    std::this_thread::sleep_for(10ms);
  }
  return true;
}

TEST_F(SessionOwnership, ANodeTakesItsLivenessAgainWhenItsConnectionIsEnded) {
  // a answers no handoff and its 60 s lease does not expire: only a's liveness decides whether b
  // may take the session.
  Node a(url_, "node-a", 60.0, false), b(url_, "node-b", 60.0, true, 0.3);
  const std::string id = open_on(a);
  ASSERT_EQ(a.submit(id, texts_, 0, 10).error, SubmitError::none);
  ASSERT_TRUE(a.storage->node_liveness().held);
  ASSERT_EQ(a.storage->node_liveness().reconnects, 0u);
  // End the server process of the connection that holds a's advisory lock (as a server restart or
  // an operator's pg_terminate_backend would).
  ASSERT_EQ(test_psql(url_,
                      "SELECT pg_terminate_backend(pid) FROM pg_locks WHERE locktype = 'advisory' AND objsubid = 1 "
                      "AND database = (SELECT oid FROM pg_database WHERE datname = current_database()) AND "
                      "((classid::bigint << 32) | objid::bigint) = hashtextextended('wikaf-node:node-a', 0)"),
            "");
  const auto ended = std::chrono::steady_clock::now();
  EXPECT_TRUE(wait_for([&] { return a.storage->node_liveness().reconnects == 1; }, 10s)) << "not taken again";
  EXPECT_LT(std::chrono::steady_clock::now() - ended, 5s);
  EXPECT_TRUE(a.storage->node_liveness().held);
  // The lock is a's again: no other process may register node-a, and b cannot take a's session.
  std::string error;
  auto other = Storage::open({url_, false, 8}, error);
  ASSERT_TRUE(other) << error;
  EXPECT_FALSE(other->register_node("node-a", error));
  EXPECT_NE(error.find("held by a live node"), std::string::npos) << error;
  SubmitResult r = b.submit(id, texts_, 10, 20);
  EXPECT_EQ(r.error, SubmitError::not_owner) << r.detail;
  EXPECT_EQ(b.storage->lease(id)->node_id, "node-a");
  // a goes on serving its session.
  EXPECT_EQ(a.submit(id, texts_, 10, 20).error, SubmitError::none);
}

TEST_F(SessionOwnership, IdleSessionsAreClosedAndTheirLeasesReleasedInACluster) {
  Node a(url_, "node-a", 10.0, true, 2.0, 1.5), b(url_, "node-b", 10.0, true, 2.0, 1.5);
  const std::string never = open_on(a);  // no epoch: in no node's memory, no lease
  const std::string streamed = open_on(a);
  ASSERT_EQ(b.submit(streamed, texts_, 0, 5).error, SubmitError::none);  // in b's memory, b's lease
  const std::string busy = open_on(a);
  const auto closed = [&](const std::string& id) {
    const auto rec = a.storage->session(id);
    return rec && rec->state == "closed";
  };
  // busy gets an epoch every 0.2 s for 3 s, twice the idle timeout: it stays open.
  for (std::size_t i = 0; i < 15; ++i) {
    ASSERT_EQ(a.submit(busy, texts_, i, i + 1).error, SubmitError::none);
    std::this_thread::sleep_for(200ms);
  }
  EXPECT_FALSE(closed(busy));
  EXPECT_TRUE(wait_for([&] { return closed(never) && closed(streamed); }, 5s));
  for (const std::string& id : {never, streamed}) {
    const auto rec = a.storage->session(id);
    ASSERT_TRUE(rec);
    EXPECT_EQ(rec->close_reason, "idle");
    const auto lease = a.storage->lease(id);
    EXPECT_TRUE(!lease || lease->node_id.empty()) << id << " still held by " << lease->node_id;
  }
}

TEST_F(SessionOwnership, AnErasureOnAnotherNodeEndsTheSessionOnItsNodeAtOnce) {
  Node a(url_, "node-a", 60.0, true), b(url_, "node-b", 60.0, true);
  std::mutex mutex;
  std::vector<std::string> ended;  // "id reason", as a's streams and feeds are told
  a.sessions->set_end_listener([&](const std::string& id, const std::string&, const std::string& reason) {
    std::lock_guard lock(mutex);
    ended.push_back(id + " " + reason);
  });
  const auto told = [&](const std::string& what) {
    std::lock_guard lock(mutex);
    return std::find(ended.begin(), ended.end(), what) != ended.end();
  };
  const std::string one = open_on(a), two = open_on(a, "runner");
  ASSERT_EQ(a.submit(one, texts_, 0, 10).error, SubmitError::none);
  ASSERT_EQ(a.submit(two, texts_, 0, 10).error, SubmitError::none);
  ASSERT_EQ(a.sessions->open_count(), 2u);
  // b deletes one's data as DELETE /v1/sessions/{id}/data does, and erases runner as DELETE
  // /v1/users/{user} does; a hears it from the bus, without a request of its own.
  b.sessions->forget(one, "deleted");
  WriteBatch del;
  del.delete_sessions.push_back(one);
  b.sessions->notify_session_deleted(del, one, "deleted");
  ASSERT_EQ(b.storage->write(std::move(del)), "");
  EXPECT_TRUE(wait_for([&] { return told(one + " deleted"); }, 2s));
  EXPECT_FALSE(a.sessions->open_session_owner(one));
  WriteBatch erase;
  erase.erase_users.push_back({"runner", nullptr});
  b.sessions->notify_user_erased(erase, "runner");
  ASSERT_EQ(b.storage->write(std::move(erase)), "");
  EXPECT_TRUE(wait_for([&] { return told(two + " erased"); }, 2s));
  EXPECT_EQ(a.sessions->open_count(), 0u);
  EXPECT_EQ(a.submit(one, texts_, 10, 11).error, SubmitError::not_found);
  EXPECT_EQ(a.submit(two, texts_, 10, 11).error, SubmitError::not_found);
}

TEST(LiveRelayBatch, RoundTripsAndSplitsAtThePayloadLimit) {
  std::deque<LiveItem> items;
  for (int i = 0; i < 40; ++i)
    items.push_back({"s_" + std::to_string(i), "user:" + std::to_string(i), "org,1", std::string(500, 'x')});
  std::size_t used = 0;
  const std::string payload = encode_live_batch("node-a", items, &used);
  EXPECT_GT(used, 5u);
  EXPECT_LT(used, 40u);
  EXPECT_LE(payload.size(), kMaxNotifyPayloadBytes);
  std::string node;
  std::vector<LiveItem> back;
  ASSERT_TRUE(decode_live_batch(payload, node, back));
  EXPECT_EQ(node, "node-a");
  ASSERT_EQ(back.size(), used);
  EXPECT_EQ(back[3].user, "user:3");
  EXPECT_EQ(back[3].org, "org,1");
  EXPECT_EQ(back[3].estimate_json, items[3].estimate_json);
  // Malformed: cut short, a wrong length, a missing comma.
  std::vector<LiveItem> none;
  EXPECT_FALSE(decode_live_batch(payload.substr(0, payload.size() - 3), node, none));
  EXPECT_FALSE(decode_live_batch("6:node-a,3:s_1,", node, none));
  EXPECT_FALSE(decode_live_batch("6:node-a;", node, none));
  EXPECT_FALSE(decode_live_batch("99999999:x,", node, none));
  // An item too large alone is skipped, not sent and not stuck.
  std::deque<LiveItem> big{{"s", "u", "o", std::string(9000, 'y')}};
  encode_live_batch("n", big, &used);
  EXPECT_EQ(used, 1u);
}

}  // namespace
}  // namespace wikaf::app
