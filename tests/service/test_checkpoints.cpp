// Session checkpoints in the service (issue 19): a session stores its engine state every N epochs
// (server/app/session_manager), atomically with the epoch that makes it due; resume() and rebuild()
// restore it and replay only the later epochs, bit for bit what a run that never stopped answers;
// a checkpoint of another format version or a corrupt one is ignored (replayed from the start);
// deleting a session or erasing its user deletes its checkpoint. The real binary is SIGKILLed
// mid-walk and restarted on its checkpoint. A replay's reader (server/app/stored_epoch_reader)
// hands out the same epochs whether it reads ahead in its own thread or not. Prints the resume
// time of a 1,800-epoch session with and without a checkpoint.
#include <signal.h>
#include <sqlite3.h>

#include <algorithm>
#include <chrono>
#include <thread>
#include <cstdio>
#include <fstream>

#include "engine/session_state.hpp"
#include "server/app/rule_bases.hpp"
#include "server/app/stored_epoch_reader.hpp"
#include "server/app/smoothed_encoder.hpp"
#include "server/codec/json_codec.hpp"
#include "server/app/session_manager.hpp"
#include "service_process.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

/// n synthetic epochs of a walk north-east at about 1.2 m/s: a GNSS fix (none in a gap of 40 s
/// every 300 s), both compasses, a barometer and the step count; seq = index. Decoded from their
/// JSON texts as the service decodes them.
std::vector<EpochInput> synthetic_walk(std::size_t n) {
  std::vector<EpochInput> out;
  for (std::size_t i = 0; i < n; ++i) {
    const double t = static_cast<double>(i);
    engine::Epoch e;
    e.t_s = t;
    e.seq = static_cast<std::int64_t>(i);
    if (i % 300 < 260) {
      engine::GnssFix f;
      f.receiver = 0;
      f.lat_deg = 48.2 + 8e-6 * t + 2e-6 * std::sin(0.37 * t);
      f.lon_deg = 16.37 + 6e-6 * t + 2e-6 * std::cos(0.23 * t);
      f.accuracy_m = 2.5 + (i % 7 == 0 ? 6.0 : 0.0);
      e.gnss.push_back(f);
    }
    e.compass.push_back({0, 0.64 + 0.05 * std::sin(0.1 * t), std::nullopt});
    e.compass.push_back({1, 0.62 + 0.04 * std::sin(0.1 * t - 0.2), std::nullopt});
    e.pressure.push_back({0, 990.0 - 0.0001 * t + 0.02 * std::sin(0.5 * t), std::nullopt});
    e.steps = engine::StepReading{static_cast<std::int64_t>(1.7 * t), std::nullopt};
    EpochInput in;
    in.raw_json = encode_epoch(e);
    std::vector<engine::Epoch> decoded;
    EXPECT_FALSE(decode_epochs(in.raw_json, decoded));
    in.epoch = decoded.at(0);
    out.push_back(std::move(in));
  }
  return out;
}

/// A storage, the knowledge base's rule bases and a session manager in-process.
struct Node {
  TempDir dir;
  std::unique_ptr<Storage> storage;
  std::unique_ptr<RuleBases> rules;
  std::unique_ptr<SessionManager> sessions;
  SessionManagerOptions options;
  /// The comparisons run pass-through: the knowledge base's deadline per epoch (50 ms) can pass on a
  /// loaded machine, and such an epoch would differ between two runs. The resume time runs it.
  explicit Node(std::int64_t checkpoint_every_epochs, const std::string& prefilter = "pass-through") {
    options.checkpoint_every_epochs = checkpoint_every_epochs;
    options.checkpoint_interval_s = 0.0;  // by count only: the same checkpoints on every run
    std::string error;
    storage = Storage::open({dir.file("n.db"), false, 64}, error);
    EXPECT_TRUE(storage) << error;
    rules = RuleBases::open(*storage, prefilter, prefilter == "clips" ? WIKAF_SOURCE_RULES_DIR : "", error);
    EXPECT_TRUE(rules) << error;
    sessions = std::make_unique<SessionManager>(*storage, *rules, options);
  }
  /// A restart: a new manager on the same storage, resumed; returns the epochs it replayed.
  std::int64_t restart() {
    sessions.reset();
    sessions = std::make_unique<SessionManager>(*storage, *rules, options);
    std::string error;
    std::int64_t replayed = 0;
    EXPECT_GE(sessions->resume(error, &replayed), 0) << error;
    return replayed;
  }
  std::string open() {
    SessionSetup setup;
    setup.origin = engine::GeoPoint{48.2, 16.37, 180.0};
    std::string error;
    auto rec = sessions->open(setup, "walker", "k_test", error);
    EXPECT_TRUE(rec) << error;
    return rec ? rec->id : "";
  }
  /// Submits epochs [from, to) in batches of `batch`; returns the estimates.
  std::vector<std::string> submit(const std::string& id, const std::vector<EpochInput>& walk, std::size_t from,
                                  std::size_t to, std::size_t batch = 25) {
    std::vector<std::string> out;
    for (std::size_t i = from; i < to; i += batch) {
      const std::vector<EpochInput> part(walk.begin() + static_cast<std::ptrdiff_t>(i),
                                         walk.begin() + static_cast<std::ptrdiff_t>(std::min(to, i + batch)));
      SubmitResult r = sessions->submit(id, part, true);
      EXPECT_EQ(r.error, SubmitError::none) << r.detail;
      out.insert(out.end(), r.estimates.begin(), r.estimates.end());
    }
    return out;
  }
};

TEST(Checkpoints, StoredEveryNEpochsWithTheEpochThatMakesThemDue) {
  Node node(40);
  const auto walk = synthetic_walk(130);
  const std::string id = node.open();
  node.submit(id, walk, 0, 39, 13);
  EXPECT_FALSE(node.storage->checkpoint(id)) << "none before 40 epochs";
  node.submit(id, walk, 39, 45, 6);  // epochs 40..45 in one batch: the checkpoint stands after 45
  auto cp = node.storage->checkpoint(id);
  ASSERT_TRUE(cp);
  EXPECT_EQ(cp->after_n, 45);
  EXPECT_EQ(cp->format_version, engine::kSessionStateFormatVersion);
  EXPECT_EQ(engine::session_state_format_version(cp->state), engine::kSessionStateFormatVersion);
  node.submit(id, walk, 45, 84, 1);
  EXPECT_EQ(node.storage->checkpoint(id)->after_n, 45) << "84 - 45 < 40";
  node.submit(id, walk, 84, 85, 1);
  EXPECT_EQ(node.storage->checkpoint(id)->after_n, 85);
}

TEST(Checkpoints, OffWhenBothAreZero) {
  Node node(0);
  const auto walk = synthetic_walk(60);
  const std::string id = node.open();
  node.submit(id, walk, 0, 60);
  EXPECT_FALSE(node.storage->checkpoint(id));
}

TEST(Checkpoints, ResumeAndRebuildFromACheckpointEqualARunThatNeverStopped) {
  const auto walk = synthetic_walk(400);
  Node reference(0);
  const std::string ref_id = reference.open();
  const std::vector<std::string> expected = reference.submit(ref_id, walk, 0, 400);
  ASSERT_EQ(expected.size(), 400u);

  Node node(50);
  const std::string id = node.open();
  std::vector<std::string> got = node.submit(id, walk, 0, 130);
  ASSERT_EQ(node.storage->checkpoint(id)->after_n, 100);  // batches of 25: due at 50 and 100, not at 125
  EXPECT_EQ(node.restart(), 30) << "only the epochs after the checkpoint are replayed";
  auto more = node.submit(id, walk, 130, 260);
  got.insert(got.end(), more.begin(), more.end());
  ASSERT_EQ(node.storage->checkpoint(id)->after_n, 255);  // due at 155, 205, 255
  std::string error;
  std::int64_t replayed = 0;
  ASSERT_TRUE(node.sessions->rebuild(id, error, &replayed)) << error;
  EXPECT_EQ(replayed, 5);
  more = node.submit(id, walk, 260, 400);
  got.insert(got.end(), more.begin(), more.end());
  ASSERT_EQ(got.size(), expected.size());
  for (std::size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], expected[i]) << "epoch " << i;
}

/// What a reader hands out, in order: each epoch's number, stored text, decisions and decoding.
std::vector<std::string> read_all(Storage& storage, const std::string& id, std::int64_t after_n, std::int64_t page_size,
                                  const std::vector<EpochRecord>* first_page, bool ahead) {
  StoredEpochReader reader(storage, id, after_n, page_size, first_page, ahead);
  std::vector<std::string> out;
  while (ReadEpoch* r = reader.next())
    out.push_back(std::to_string(r->record.n) + " " + r->record.raw_json + " " + r->record.decisions + " " +
                  (r->decodes ? encode_epoch(r->epoch) : "no") + " " + (r->decisions_play ? "plays" : "-"));
  return out;
}

TEST(StoredEpochReader, ReadingAheadHandsOutTheSameEpochsInTheSameOrder) {
  const auto walk = synthetic_walk(300);
  Node node(0, "clips");  // the decisions of the knowledge base stored with each epoch
  const std::string id = node.open();
  node.submit(id, walk, 0, 300, 100);
  const std::vector<std::string> all = read_all(*node.storage, id, 0, 1000, nullptr, false);
  ASSERT_EQ(all.size(), 300u);
  ASSERT_EQ(all[0].rfind("1 ", 0), 0u);
  EXPECT_GT(std::count_if(all.begin(), all.end(), [](const std::string& e) { return e.ends_with(" plays"); }), 250)
      << "the stored decisions decode";
  for (std::int64_t after : {0, 37, 44, 299, 300})  // 44: 256 epochs left, the read-ahead's page
    for (std::int64_t page : {1, 63, 64, 65, 100, 300, 1000}) {
      const std::vector<std::string> expected(all.begin() + after, all.end());
      EXPECT_EQ(read_all(*node.storage, id, after, page, nullptr, false), expected) << after << ", " << page;
      EXPECT_EQ(read_all(*node.storage, id, after, page, nullptr, true), expected) << after << ", " << page;
      // The first page already read (a rebuild's reads): the same again.
      const std::vector<EpochRecord> first = node.storage->epoch_inputs(id, after, page);
      EXPECT_EQ(read_all(*node.storage, id, after, page, &first, false), expected) << after << ", " << page;
      EXPECT_EQ(read_all(*node.storage, id, after, page, &first, true), expected) << after << ", " << page;
    }
}

TEST(StoredEpochReader, ACallerThatStopsEarlyStopsItsThread) {
  // The thread waits while its chunks are not taken: destroying the reader wakes it and waits for
  // it, whether nothing, a few or most of the epochs were taken. A reader that did not stop its
  // thread hangs here (the test's time limit) or ends the process (a joinable std::thread).
  const auto walk = synthetic_walk(1200);
  Node node(0);
  const std::string id = node.open();
  node.submit(id, walk, 0, 1200, 100);
  for (int taken : {0, 1, 3, 700, 1199}) {
    StoredEpochReader reader(*node.storage, id, 0, 10, nullptr, true);
    for (int i = 0; i < taken; ++i) {
      ReadEpoch* r = reader.next();
      ASSERT_TRUE(r);
      EXPECT_EQ(r->record.n, i + 1);
    }
    if (taken == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));  // the queue full, waiting
  }
}

TEST(SmoothedTrack, OnlySoManyPlacesAreGivenAndEachIsGivenBack) {
  const auto walk = synthetic_walk(60);
  Node node(0);
  const std::string id = node.open();
  node.submit(id, walk, 0, 60);
  const std::optional<SessionRecord> record = node.storage->session(id);
  ASSERT_TRUE(record);
  std::vector<SessionManager::SmoothingPlace> taken;
  for (int i = 0; i < SessionManager::kSmoothedTracksAtOnce; ++i) {
    auto place = node.sessions->take_smoothing_place();
    ASSERT_TRUE(place) << i;
    taken.push_back(std::move(*place));  // a moved place is given back once, by its new holder
  }
  EXPECT_FALSE(node.sessions->take_smoothing_place());
  std::string error;
  const auto track = node.sessions->smoothed_track(*record, taken.back(), error);
  ASSERT_TRUE(track) << error;
  EXPECT_EQ(track->size(), 60u);
  EXPECT_FALSE(node.sessions->take_smoothing_place()) << "the caller holds its place until it lets go";
  taken.pop_back();
  EXPECT_TRUE(node.sessions->take_smoothing_place());
  taken.clear();
  for (int i = 0; i < SessionManager::kSmoothedTracksAtOnce; ++i)
    taken.push_back(*node.sessions->take_smoothing_place());
  EXPECT_FALSE(node.sessions->take_smoothing_place());
}

TEST(SmoothedEncoder, EncodesEveryEstimateOnceWhateverTheProgressSays) {
  // The records come out as the final estimates encoded one after the other, flagged SMOOTHED
  // and without explanation: progress one estimate at a time (as the backward pass tells it), in
  // large steps, only once at the end, or never (finish alone). Each estimate is written, as the
  // pass writes it, just before the progress that says it is final: an encoder that encoded one
  // earlier would encode its unwritten value (most surely in steps of 100, where the test gives the
  // thread time after each progress before it writes more).
  constexpr std::size_t n = 300;
  std::vector<engine::Estimate> smoothed(n);
  for (std::size_t i = 0; i < n; ++i) {
    smoothed[i].t_s = static_cast<double>(i);
    smoothed[i].valid = true;
    smoothed[i].x_north_m = 0.25 * static_cast<double>(i);
    smoothed[i].flags = {"GNSS_OUTLIER"};
    smoothed[i].reasons.push_back({"GNSS_OUTLIER", "test", "gnss[0]", "explained"});
  }
  std::vector<std::string> expected(n);
  for (std::size_t i = 0; i < n; ++i) {
    engine::Estimate e = smoothed[i];
    e.flags.push_back("SMOOTHED");
    expected[i] = encode_estimate(e, false);
  }
  ASSERT_NE(expected[1], expected[2]);
  // With its thread, and without one (a short track's encoder), where finish() encodes them all.
  for (bool in_thread : {true, false})
    for (std::size_t step : {std::size_t{1}, std::size_t{7}, std::size_t{100}, std::size_t{200}, n, std::size_t{0}}) {
      std::vector<engine::Estimate> estimates(n);  // not yet written by the pass
      std::vector<EpochRecord> records(n);
      SmoothedEncoder encoder(records, in_thread);
      ASSERT_EQ(encoder.threaded(), in_thread);
      std::size_t first = n;
      if (step > 0)
        while (first > 0) {
          const std::size_t was = first;
          first -= std::min(step, first);
          for (std::size_t i = first; i < was; ++i) estimates[i] = smoothed[i];
          encoder.progress(first, estimates);
          if (step == 100) std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
      for (std::size_t i = 0; i < first; ++i) estimates[i] = smoothed[i];  // the pass's end
      encoder.finish(estimates);
      for (std::size_t i = 0; i < n; ++i)
        ASSERT_EQ(records[i].estimate_json, expected[i]) << "step " << step << ", " << i << ", thread " << in_thread;
    }
  for (bool in_thread : {true, false}) {
    std::vector<EpochRecord> records(n);
    std::vector<engine::Estimate> fewer(n - 1);
    SmoothedEncoder encoder(records, in_thread);
    EXPECT_THROW(encoder.progress(0, fewer), std::invalid_argument);
    EXPECT_THROW(encoder.finish(fewer), std::invalid_argument);
  }
}

TEST(SmoothedEncoder, ABackwardPassThatEndsEarlyStopsItsThread) {
  // A pass that throws leaves the encoder without finish(): destroying it wakes its thread and
  // waits for it. An encoder that did not hangs here or ends the process (a joinable std::thread).
  for (std::size_t told : {std::size_t{300}, std::size_t{299}, std::size_t{100}}) {
    std::vector<engine::Estimate> estimates(300);
    std::vector<EpochRecord> records(300);
    SmoothedEncoder encoder(records, true);
    encoder.progress(told, estimates);
  }
}

/// Replaces the session's stored checkpoint.
void put_checkpoint(Storage& storage, const CheckpointRecord& c) {
  WriteBatch b;
  b.put_checkpoints.push_back(c);
  ASSERT_EQ(storage.write(std::move(b)), "");
}

TEST(Checkpoints, AnotherVersionOrACorruptOneIsIgnoredAndTheSessionReplayedFromItsStart) {
  const auto walk = synthetic_walk(200);
  Node reference(0);
  const std::string ref_id = reference.open();
  const std::vector<std::string> expected = reference.submit(ref_id, walk, 0, 200);

  Node node(50);
  const std::string id = node.open();
  std::vector<std::string> got = node.submit(id, walk, 0, 120);
  CheckpointRecord cp = *node.storage->checkpoint(id);
  ASSERT_EQ(cp.after_n, 100);
  // An older version's checkpoint: ignored (its bytes would decode).
  cp.format_version = engine::kSessionStateFormatVersion - 1;
  put_checkpoint(*node.storage, cp);
  EXPECT_EQ(node.restart(), 120) << "replayed from the start";
  auto more = node.submit(id, walk, 120, 140);
  got.insert(got.end(), more.begin(), more.end());
  // Corrupt bytes under the right version: ignored too.
  cp = *node.storage->checkpoint(id);
  cp.state[cp.state.size() / 2] ^= 0x5a;
  put_checkpoint(*node.storage, cp);
  EXPECT_EQ(node.restart(), 140);
  // A checkpoint that claims to stand after more epochs than are stored: ignored.
  cp = *node.storage->checkpoint(id);
  cp.state[cp.state.size() / 2] ^= 0x5a;
  cp.after_n = 1000;
  put_checkpoint(*node.storage, cp);
  EXPECT_EQ(node.restart(), 140);
  more = node.submit(id, walk, 140, 200);
  got.insert(got.end(), more.begin(), more.end());
  ASSERT_EQ(got.size(), expected.size());
  for (std::size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], expected[i]) << "epoch " << i;
}

TEST(Checkpoints, DeletedWithTheirSessionAndWithAnErasedUser) {
  Node node(10);
  const auto walk = synthetic_walk(20);
  const std::string a = node.open(), b = node.open();
  node.submit(a, walk, 0, 20);
  node.submit(b, walk, 0, 20);
  ASSERT_TRUE(node.storage->checkpoint(a));
  ASSERT_TRUE(node.storage->checkpoint(b));
  node.sessions->forget(a, "deleted");
  WriteBatch del;
  del.delete_sessions.push_back(a);
  ASSERT_EQ(node.storage->write(std::move(del)), "");
  EXPECT_FALSE(node.storage->checkpoint(a));
  EXPECT_TRUE(node.storage->checkpoint(b)) << "another session's stays";
  node.sessions->forget_user("walker", "erased");
  WriteBatch erase;
  erase.erase_users.push_back({"walker", nullptr});
  ASSERT_EQ(node.storage->write(std::move(erase)), "");
  EXPECT_FALSE(node.storage->checkpoint(b));
  // No row is left behind under the foreign keys either.
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open_v2(node.dir.file("n.db").c_str(), &h, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(h, "SELECT count(*) FROM checkpoints", -1, &st, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int64(st, 0), 0);
  sqlite3_finalize(st);
  sqlite3_close(h);
}

TEST(Checkpoints, ResumeTimeOfA1800EpochSessionWithAndWithoutACheckpoint) {
  const auto walk = synthetic_walk(1800);
  double took_s[2] = {0, 0};
  std::int64_t replayed[2] = {0, 0};
  for (int with = 0; with < 2; ++with) {
    Node node(with ? 300 : 0, "clips");
    const std::string id = node.open();
    node.submit(id, walk, 0, 1800, 100);
    const auto t0 = std::chrono::steady_clock::now();
    replayed[with] = node.restart();
    took_s[with] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  EXPECT_EQ(replayed[0], 1800);
  EXPECT_EQ(replayed[1], 0);
  std::printf(
      "[checkpoints] resume of one session with 1800 stored epochs (knowledge base on): %.1f ms replaying "
      "all of them, %.1f ms from its checkpoint\n",
      took_s[0] * 1e3, took_s[1] * 1e3);
}

// --- the real binary, SIGKILLed ---

std::string sqlite_query(const std::string& db, const std::string& sql) {
  sqlite3* h = nullptr;
  std::string out;
  if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READWRITE, nullptr) == SQLITE_OK) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr) == SQLITE_OK) {
      while (sqlite3_step(st) == SQLITE_ROW)
        for (int c = 0; c < sqlite3_column_count(st); ++c) {
          const unsigned char* t = sqlite3_column_text(st, c);
          out += (out.empty() ? "" : ",") + std::string(t ? reinterpret_cast<const char*>(t) : "null");
        }
      sqlite3_finalize(st);
    } else {
      out = std::string("error: ") + sqlite3_errmsg(h);
    }
  }
  sqlite3_close(h);
  return out;
}

/// The resumed_epochs of the log's "listening" lines, in order.
std::vector<std::int64_t> resumed_epochs_lines(const std::string& log) {
  std::ifstream in(log);
  std::string line;
  std::vector<std::int64_t> out;
  while (std::getline(in, line)) {
    const json j = json::parse(line, nullptr, false);
    if (j.is_object() && j.value("event", "") == "listening") out.push_back(j.value("resumed_epochs", -1LL));
  }
  return out;
}

/// The resumed_epochs of the start-up line number `start` (1, 2, ...) of the log, waited for up to
/// 10 s: the port is known before the log line is written; -1 if it does not come.
std::int64_t resumed_epochs_of_start(const std::string& log, std::size_t start) {
  for (int i = 0; i < 1000; ++i) {
    const auto lines = resumed_epochs_lines(log);
    if (lines.size() >= start) return lines[start - 1];
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return -1;
}

TEST(Checkpoints, SigkilledServiceResumesFromItsCheckpointBitForBit) {
  TempDir dir;
  const std::string db = dir.file("cp.db"), log = dir.file("server.log");
  const std::vector<std::string> args = {"--prefilter",
                                         "pass-through",
                                         "--log-level",
                                         "info",
                                         "--checkpoint-every-epochs",
                                         "20",
                                         "--checkpoint-interval-s",
                                         "0"};
  const std::vector<std::string> env = {std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey};
  const std::vector<std::string> epochs = walk_epochs_json();
  const std::vector<std::string> reference = reference_estimates(epochs);
  const std::size_t n = epochs.size();
  ASSERT_GT(n, 130u);
  std::string key, id;
  std::vector<json> got;
  const auto send = [&](Api& api, std::size_t from, std::size_t to) {
    for (std::size_t i = from; i < to; i += 10) {
      auto r = api.call("POST", "/v1/sessions/" + id + "/epochs", key, json_array(epochs, i, std::min(to, i + 10)));
      ASSERT_EQ(r.status, 200) << r.body;
      const json answer = body_json(r);
      for (const json& e : answer["estimates"]) got.push_back(e);
    }
  };
  {
    ServiceProcess server(db, log, args, env);
    ASSERT_GT(server.port(), 0) << server.output();
    Api api{server.port()};
    key = api.make_key("device", "walker");
    id = api.open_session(key);
    send(api, 0, 70);
    const int status = server.stop(SIGKILL);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  }
  EXPECT_EQ(sqlite_query(db, "SELECT after_n, format_version FROM checkpoints"),
            "60," + std::to_string(engine::kSessionStateFormatVersion))
      << "batches of 10: due at 20, 40 and 60";
  {
    ServiceProcess server(db, log, args, env);
    ASSERT_GT(server.port(), 0) << server.output();
    EXPECT_EQ(resumed_epochs_of_start(log, 2), 10) << "resumed from the checkpoint after epoch 60";
    Api api{server.port()};
    send(api, 70, 115);
    const int status = server.stop(SIGKILL);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  }
  EXPECT_EQ(sqlite_query(db, "SELECT after_n FROM checkpoints"), "100");
  // A checkpoint of an older format version: ignored, the session replayed from its start.
  EXPECT_EQ(sqlite_query(db, "UPDATE checkpoints SET format_version = 0"), "");
  {
    ServiceProcess server(db, log, args, env);
    ASSERT_GT(server.port(), 0) << server.output();
    EXPECT_EQ(resumed_epochs_of_start(log, 3), 115);
    Api api{server.port()};
    send(api, 115, n);
    ASSERT_EQ(got.size(), n);
    for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(got[i], json::parse(reference[i])) << "epoch " << i;
    const json track = body_json(api.call("GET", "/v1/sessions/" + id + "/track?limit=10000", key));
    ASSERT_EQ(track["items"].size(), n);
    for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(track["items"][i], json::parse(reference[i])) << "stored " << i;
    const int status = server.stop(SIGTERM);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
  std::ifstream in(log);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("checkpoint_ignored"), std::string::npos) << "the ignored checkpoint is logged";
}

}  // namespace
}  // namespace wikaf::app
