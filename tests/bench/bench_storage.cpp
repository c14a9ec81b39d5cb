// Storage benchmark: estimates per second committed through app::Storage::write (the writer thread's
// group commit), with the writes the session manager makes for each batch (the epochs with their
// raw and estimate JSON, and the session's progress). W writer threads, each its own session, batches
// of B epochs, for S seconds each. Prints rows of the table of scripts/bench.sh.
// Then the stored bytes per epoch: a one-hour walk judged by the knowledge base (the service's
// default), stored as the session manager stores it (batches of 100: the raw epoch and the estimate
// with its explanation), and the database's bytes by table and index (Storage::space_report).
// With WIKAF_BENCH_PG_URL set (a PostgreSQL database, e.g. scripts/pg_local.sh's), the same rows
// once more against PostgreSQL (its epochs: one multi-row INSERT per batch).
// Usage: wikaf_bench_storage [SECONDS] [full|normal]
#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "bench_walk.hpp"
#include "engine/session.hpp"
#include "server/codec/json_codec.hpp"
#include "server/app/session_manager.hpp"
#include "server/store/storage.hpp"
#ifdef WIKAF_HAVE_CLIPS
#include "engine/clips/clips_prefilter.hpp"
#endif

using namespace wikaf;
using bench::fmt;
using bench::row;
using Clock = std::chrono::steady_clock;

namespace {
/// The disk under the database: latency of fdatasync after a 16 KB write into a file of 4 MB
/// written before, as a commit pays it (synchronous=FULL) when SQLite reuses its WAL from the start.
/// Its tail bounds the tail of every answer that waits for a commit.
void disk_sync_row(const std::string& dir, double seconds) {
  const std::string path = dir + "/fsync-probe.bin";
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  if (fd < 0) return;
  std::vector<char> block(16384, 'x');
  constexpr off_t kFileBytes = 4 << 20;
  for (off_t at = 0; at < kFileBytes; at += static_cast<off_t>(block.size()))
    if (::pwrite(fd, block.data(), block.size(), at) != static_cast<ssize_t>(block.size())) break;
  ::fsync(fd);
  std::vector<double> ms;
  off_t at = 0;
  const auto t0 = Clock::now();
  while (std::chrono::duration<double>(Clock::now() - t0).count() < seconds) {
    if (::pwrite(fd, block.data(), block.size(), at) != static_cast<ssize_t>(block.size())) break;
    at = (at + static_cast<off_t>(block.size())) % kFileBytes;
    const auto a = Clock::now();
    if (::fdatasync(fd) != 0) break;
    ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - a).count());
  }
  ::close(fd);
  std::filesystem::remove(path);
  if (ms.empty()) return;
  row("storage", "disk: fdatasync after a 16 KB overwrite (a WAL commit's wait)",
      fmt("%zu syncs: p50 %.2f ms, p99 %.2f ms, p99.9 %.2f ms, max %.1f ms", ms.size(), bench::percentile(ms, 0.5),
          bench::percentile(ms, 0.99), bench::percentile(ms, 0.999), *std::max_element(ms.begin(), ms.end())),
      "-");
}
/// Opens a bench session of the given id in storage; the record (for its progress later), or
/// nothing if the write failed.
std::optional<app::SessionRecord> open_bench_session(app::Storage& storage, const std::string& id) {
  app::SessionRecord s;
  s.id = id;
  s.user = "bench";
  s.key_id = "k_bench";
  s.device_profile = "default";
  s.motion_model = "causal";
  s.setup_json = "{}";
  s.created_unix_s = s.updated_unix_s = app::unix_now_s();
  app::WriteBatch open;
  open.insert_sessions.push_back(s);
  if (!storage.write(std::move(open)).empty()) return std::nullopt;
  return s;
}

/// The hour walk as the service stores it, judged by `prefilter`; its bytes by part.
void stored_bytes_rows(const std::string& dir, const engine::Prefilter& prefilter, const std::string& prefilter_name) {
  const engine::Scenario sc = bench::hour_walk();
  engine::SimulationOptions so;
  so.seed = 1234;  // not a seed the dictionaries were trained on (42, 7)
  engine::SessionOptions opt;
  opt.origin = sc.origin;
  opt.track_floor = true;
  opt.keep_history = false;
  engine::Session session(opt, prefilter);
  session.record_decisions(true);  // stored with each epoch, as the session manager does
  app::StorageOptions o;
  o.path = dir + "/stored-bytes.db";
  std::string error;
  auto storage = app::Storage::open(o, error);
  if (!storage) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return;
  }
  const auto opened = open_bench_session(*storage, "s_0123456789abcdef0123");  // the service's id length
  if (!opened) return;
  app::SessionRecord s = *opened;
  std::int64_t n = 0, explanation_bytes = 0, raw_text_bytes = 0, estimate_text_bytes = 0;
  app::WriteBatch b;
  for (auto& se : engine::simulate(sc, so)) {
    se.epoch.seq = n;
    app::EpochRecord r;
    r.n = ++n;
    r.seq = se.epoch.seq;
    r.t_s = se.epoch.t_s;
    r.raw_json = app::encode_epoch(se.epoch);
    app::EncodedEstimate both = app::encode_estimate_both(session.process(se.epoch), true);
    explanation_bytes += static_cast<std::int64_t>(both.with_explanation.size() - both.plain.size());
    raw_text_bytes += static_cast<std::int64_t>(r.raw_json.size());
    estimate_text_bytes += static_cast<std::int64_t>(both.with_explanation.size());
    r.estimate_json = std::move(both.with_explanation);
    r.decisions = session.last_decisions();
    r.received_unix_s = app::unix_now_s();
    b.insert_epochs.emplace_back(s.id, std::move(r));
    if (b.insert_epochs.size() == 100) {
      s.epochs = n, s.last_seq = n - 1, s.last_t_s = se.epoch.t_s, s.updated_unix_s = app::unix_now_s();
      b.update_progress.push_back(s);
      storage->write(std::move(b));
      b = app::WriteBatch();
    }
  }
  if (!b.insert_epochs.empty()) storage->write(std::move(b));
  const app::SpaceReport rep = storage->space_report();
  if (rep.epochs == 0) return;
  const auto per = [&](std::int64_t bytes) { return static_cast<double>(bytes) / static_cast<double>(rep.epochs); };
  row("storage",
      fmt("database bytes per stored epoch, a one-hour walk (%lld epochs, seed 1234, %s, batches of 100)",
          static_cast<long long>(rep.epochs), prefilter_name.c_str()),
      fmt("%.0f B (file %.1f MB)", per(rep.file_bytes), static_cast<double>(rep.file_bytes) / 1e6), "halve it");
  row("storage", "  raw epoch: its text (as received) / as stored (zstd with its dictionary)",
      fmt("%.0f B / %.0f B", per(raw_text_bytes), per(rep.raw_json_bytes)), "-");
  row("storage", "  estimate: its text (of which the explanation in words) / as stored (zstd with its dictionary)",
      fmt("%.0f B (%.0f B) / %.0f B", per(estimate_text_bytes), per(explanation_bytes), per(rep.estimate_json_bytes)),
      "-");
  row("storage", "  the prefilter's decisions, which a replay plays back (engine/prefilter_record, as stored)",
      fmt("%.0f B", per(rep.decisions_bytes)), "-");
  std::string pages;
  for (const auto& obj : rep.objects)
    if (obj.bytes * 100 >= rep.file_bytes)  // 1 % of the file or more
      pages += fmt("%s%s %.0f B", pages.empty() ? "" : ", ", obj.name.c_str(), per(obj.bytes));
  row("storage", "  pages by table and index, 1 % of the file or more (dbstat, per epoch)", pages, "-");
}
}  // namespace

int main(int argc, char** argv) {
  const double seconds = argc > 1 ? std::max(0.5, std::atof(argv[1])) : 3.0;
  const bool full = !(argc > 2 && std::string(argv[2]) == "normal");
  std::string templ = (std::filesystem::temp_directory_path() / "wikaf-bench-storage-XXXXXX").string();
  if (!::mkdtemp(templ.data())) return 1;
  disk_sync_row(templ, 2 * seconds);

  // Realistic records: the hour walk's epochs and their estimates with the explanation.
  engine::SimulationOptions so;
  so.seed = 42;
  const engine::Scenario sc = bench::hour_walk();
  engine::SessionOptions opt;
  opt.origin = sc.origin;
  const engine::PassThroughPrefilter pf;
  engine::Session session(opt, pf);
  std::vector<app::EpochRecord> records;
  std::int64_t seq = 0;
  for (auto& se : engine::simulate(sc, so)) {
    se.epoch.seq = seq++;
    app::EpochRecord r;
    r.seq = se.epoch.seq;
    r.t_s = se.epoch.t_s;
    r.raw_json = app::encode_epoch(se.epoch);
    r.estimate_json = app::encode_estimate(session.process(se.epoch), true);
    records.push_back(std::move(r));
  }
  std::size_t bytes = 0;
  for (const auto& r : records) bytes += r.raw_json.size() + r.estimate_json.size();

  int run = 0;
  std::vector<std::string> backends = {"sqlite"};
  const char* pg_url = std::getenv("WIKAF_BENCH_PG_URL");
  if (pg_url && *pg_url) backends.push_back("postgresql");
  for (const std::string& backend : backends)
    for (int batch : {1, 100}) {
      for (int writers : {1, 64}) {
        app::StorageOptions o;
        o.path = backend == "sqlite" ? templ + "/bench" + std::to_string(run) + ".db" : std::string(pg_url);
        const std::string prefix = fmt("s_bench_%d_%d_", static_cast<int>(::getpid()), run++);
        o.synchronous_full = full;
        std::string error;
        auto storage = app::Storage::open(o, error);
        if (!storage) {
          std::fprintf(stderr, "%s\n", error.c_str());
          return 1;
        }
        std::atomic<std::uint64_t> committed{0}, failed{0};
        std::atomic<bool> go{false};
        std::vector<std::thread> threads;
        Clock::time_point t0;
        for (int w = 0; w < writers; ++w) {
          threads.emplace_back([&, w] {
            const auto opened = open_bench_session(*storage, prefix + std::to_string(w));
            if (!opened) {
              ++failed;
              return;
            }
            app::SessionRecord s = *opened;
            while (!go.load()) std::this_thread::yield();
            std::size_t next = 0;
            std::int64_t n = 0;
            while (std::chrono::duration<double>(Clock::now() - t0).count() < seconds) {
              app::WriteBatch b;
              for (int i = 0; i < batch; ++i, ++next) {
                app::EpochRecord r = records[next % records.size()];
                r.n = ++n;
                r.seq = n;
                r.t_s = static_cast<double>(n);
                r.received_unix_s = app::unix_now_s();
                b.insert_epochs.emplace_back(s.id, std::move(r));
              }
              s.epochs = n, s.last_seq = n, s.last_t_s = static_cast<double>(n), s.updated_unix_s = app::unix_now_s();
              b.update_progress.push_back(s);
              if (storage->write(std::move(b)).empty())
                committed += static_cast<std::uint64_t>(batch);
              else
                ++failed;
            }
          });
        }
        t0 = Clock::now();
        go = true;
        for (auto& t : threads) t.join();
        const double elapsed_s = std::chrono::duration<double>(Clock::now() - t0).count();
        const app::WriterStats st = storage->writer_stats();
        row("storage",
            backend == "sqlite"
                ? fmt("estimates committed, batches of %d, %d writer thread%s (Storage::write, synchronous=%s)", batch,
                      writers, writers > 1 ? "s" : "", full ? "FULL" : "NORMAL")
                : fmt("estimates committed, batches of %d, %d writer thread%s (Storage::write, PostgreSQL)", batch,
                      writers, writers > 1 ? "s" : ""),
            fmt("%.0f estimates/s; %.0f commits/s, %.1f batches per commit; %llu failed",
                static_cast<double>(committed.load()) / elapsed_s, static_cast<double>(st.commits) / elapsed_s,
                st.commits ? static_cast<double>(st.batches) / static_cast<double>(st.commits) : 0.0,
                static_cast<unsigned long long>(failed.load())),
            "-");
      }
    }
  std::fprintf(stderr, "storage benchmark: %zu bytes of JSON per epoch on average\n", bytes / records.size());
#ifdef WIKAF_HAVE_CLIPS
  wikaf::clips::LoadResult loaded = wikaf::clips::ClipsPrefilter::load(WIKAF_SOURCE_RULES_DIR);
  if (!loaded.ok()) {
    std::fprintf(stderr, "%s\n", loaded.error_text().c_str());
    return 1;
  }
  stored_bytes_rows(templ, *loaded.prefilter, "knowledge base");
#else
  stored_bytes_rows(templ, pf, "pass-through");
#endif
  std::error_code ec;
  std::filesystem::remove_all(templ, ec);
  return 0;
}
