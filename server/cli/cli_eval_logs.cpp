// wikaf eval LOG...: recorded smartphone walks (GetSensorData logs) through the engine.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "clients/import/report_html.hpp"
#include "server/cli/cli_eval.hpp"
#include "tools/eval/log_eval.hpp"
#include "server/app/prefilters.hpp"

namespace wikaf::app {

namespace {

const char* kEvalLogsHelp =
    "wikaf eval [options] LOG...\n"
    "Runs recorded GetSensorData logs (e.g. the IPIN 2023 Track 3 walks) through the in-process engine.\n"
    "Per log: the first POSI landmark is the start anchor (position, floor, time); everything after it comes\n"
    "from the phone's sensors. Writes into --out-dir (default: the current directory)\n"
    "  <log>.estimates.csv  the live filter, t,lat,lon,floor,sigma_m,mode (t = AppTimestamp s, one row per\n"
    "                       epoch, --rate-hz, default 2, from the first landmark to the last)\n"
    "  <log>.smoothed.csv   the RTS-smoothed walk, same columns\n"
    "  <log>.trace.csv      per-epoch filter state (speed, heading, step scale, compass offsets, the\n"
    "                       gyroscope's rate bias, GNSS innovations and statuses) for diagnosis\n"
    "and the HTML report --report (default <out-dir>/eval-report.html), one plot per walk.\n"
    "Prints per log and pooled the competition score (75th percentile of horizontal error + 15 m x floor\n"
    "error at the landmarks after the first), median, r.m.s. and floor hit rate for the live filter, the\n"
    "smoothed walk, raw GNSS and steps-and-heading alone. A prefilter other than pass-through is run again\n"
    "as pass-through (innovation gating alone) and compared per walk and pooled: live, smoothed and floors of\n"
    "both, and the shares of the landmarks within 1 and 2 sigma of the track (squared Mahalanobis distance of\n"
    "the horizontal error at most 1 and 4; an honest 2-D Gaussian gives 39 % and 86 %). Then the situations\n"
    "the prefilter reported per walk, in epochs.\n"
    "For LOGs --model is causal (default) or circular, --prefilter pass-through or clips (default: clips when\n"
    "built in), and --drop-satless drops GNSS fixes with no satellites in use (default: keep, as low-quality\n"
    "fixes).\n"
    "Device profile: the stochastic model is the 'phone' profile (compass offset prior 20 deg, phone\n"
    "GNSS, Weinberg steps); --profile paper-table1 (or WIKAF_DEVICE_PROFILE=paper-table1) selects the paper's Table 1\n"
    "instruments instead.\n"
    "Exit status 0, or 1 when a log cannot be read, has no landmarks, or an output cannot be written.\n\n";

void print_row(const char* walk, const char* method, const import::ScoreSummary& s) {
  std::printf("%-26s %-16s %3zu %8.2f %8.2f %8.2f %7.0f %%\n", walk, method, s.count, s.p75_m, s.median_m, s.rms_m,
              100.0 * s.floor_hit_rate);
}

void print_header() {
  std::printf("%-26s %-16s %3s %8s %8s %8s %9s\n", "walk", "method", "n", "score m", "median m", "rms m", "floor hit");
}

std::string short_name(const std::string& name) {
  // IPIN2023_T3_TrainingTrial01_repetition01 -> 01_rep01
  const auto trial = name.find("Trial");
  const auto rep = name.find("repetition");
  if (trial != std::string::npos && rep != std::string::npos && rep > trial)
    return name.substr(trial + 5, 3) + "rep" + name.substr(rep + 10);
  return name;
}

/// The log evaluation's options from the arguments; an exit status when they are wrong for logs.
std::optional<int> log_options(const EvalArguments& args, LogEvalOptions& opt) {
  if (!args.simulation_only.empty()) {
    std::fprintf(stderr, "wikaf eval: --%s is for simulated scenarios, not for LOG files\n%s",
                 args.simulation_only.front().c_str(), kEvalLogsHelp);
    return 1;
  }
  std::string error;
  if (!parse_motion_model(args.model.empty() ? "causal" : args.model, opt.motion_model, error)) {
    std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
    return 1;
  }
  std::string profile_text = args.profile;
  if (profile_text.empty()) {
    if (const char* env = std::getenv("WIKAF_DEVICE_PROFILE"); env && *env) profile_text = env;
  }
  if (!profile_text.empty() && !engine::parse_device_profile(profile_text, opt.profile, error)) {
    std::fprintf(stderr, "wikaf eval: --profile: %s\n", error.c_str());
    return 2;
  }
  if (!args.rate_hz.empty()) {
    char* end = nullptr;
    opt.epoch_rate_hz = std::strtod(args.rate_hz.c_str(), &end);
    if (*end || !(opt.epoch_rate_hz >= 2.0 && opt.epoch_rate_hz <= 100.0)) {
      std::fprintf(stderr, "wikaf eval: --rate-hz must be a number from 2 to 100\n");
      return 1;
    }
  }
  opt.drop_no_satellite_fixes = args.drop_satless;
  return std::nullopt;
}

/// Evaluates every log and writes its CSV files; false in failed when one could not be read or written.
std::vector<LogEvalResult> evaluate_logs(const std::vector<std::string>& logs, const engine::Prefilter& prefilter,
                                         const LogEvalOptions& opt, const std::filesystem::path& out_dir,
                                         bool& failed) {
  std::string error;
  std::vector<LogEvalResult> results;
  for (const std::string& path : logs) {
    std::optional<LogEvalResult> r = evaluate_log(path, prefilter, opt, error);
    if (!r) {
      std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
      failed = true;
      continue;
    }
    for (const auto& [suffix, rows] :
         {std::pair{".estimates.csv", &r->live}, std::pair{".smoothed.csv", &r->smoothed}}) {
      if (!write_track_csv(out_dir / (r->name + suffix), *rows, error)) {
        std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
        failed = true;
      }
    }
    if (!write_trace_csv(out_dir / (r->name + ".trace.csv"), r->trace, error)) {
      std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
      failed = true;
    }
    results.push_back(std::move(*r));
  }
  return results;
}

/// The pooled scores of the four methods, in the order live, smoothed, raw GNSS, steps + heading.
struct PooledScores {
  import::ScoreSummary live, smoothed, gnss, pdr;
};

/// Prints the score table (per walk and pooled) and the walks' details; returns the pooled scores.
PooledScores print_scores(const std::vector<LogEvalResult>& results, const LogEvalOptions& opt,
                          const engine::Prefilter& prefilter) {
  std::printf("wikaf eval: %zu recorded walk(s); model %s, prefilter %s, device profile %s, %.3g Hz epochs\n",
              results.size(), engine::to_string(opt.motion_model), prefilter.name().c_str(),
              engine::to_string(opt.profile), opt.epoch_rate_hz);
  std::printf(
      "score = 75th percentile of (horizontal error + 15 m x |floor error|) at the landmarks after the first\n\n");
  print_header();
  std::vector<import::WalkScore> live, smoothed, gnss, pdr;
  for (const LogEvalResult& r : results) {
    const std::string n = short_name(r.name);
    print_row(n.c_str(), "live filter", r.live_score.summary);
    print_row(n.c_str(), "RTS smoothed", r.smoothed_score.summary);
    print_row(n.c_str(), "raw GNSS", r.gnss_score.summary);
    print_row(n.c_str(), "steps + heading", r.pdr_score.summary);
    live.push_back(r.live_score);
    smoothed.push_back(r.smoothed_score);
    gnss.push_back(r.gnss_score);
    pdr.push_back(r.pdr_score);
  }
  const PooledScores p{import::pool(live), import::pool(smoothed), import::pool(gnss), import::pool(pdr)};
  print_row("pooled", "live filter", p.live);
  print_row("pooled", "RTS smoothed", p.smoothed);
  print_row("pooled", "raw GNSS", p.gnss);
  print_row("pooled", "steps + heading", p.pdr);
  std::printf("\n");
  for (const LogEvalResult& r : results) {
    std::printf("%-26s %s %s, %zu epochs, GNSS fixes used %zu/%zu, filter resets %d, floor changes %d\n",
                short_name(r.name).c_str(), r.phone.manufacturer.c_str(), r.phone.model.c_str(), r.epochs, r.fixes_used,
                r.fixes_offered, r.resets, r.floor_transitions);
  }
  return p;
}

double percent_change(double value, double base) { return base > 0.0 ? 100.0 * (value / base - 1.0) : 0.0; }

/// The prefilter against pass-through (innovation gating alone) per walk and pooled: live, smoothed
/// and floors of both, and the prefilter's 1-sigma / 2-sigma shares at the landmarks.
void print_comparison(const std::vector<LogEvalResult>& results, const std::vector<LogEvalResult>& base,
                      const std::string& prefilter) {
  std::printf("\n%s against pass-through (innovation gating alone): score m, floor hits; shares of the landmarks\n",
              prefilter.c_str());
  std::printf("within 1 and 2 sigma of the %s track (2-D Gaussian: 39 %% and 86 %%)\n", prefilter.c_str());
  std::printf("%-10s %7s %7s %6s | %7s %7s %6s | %8s | %6s %6s %6s %6s\n", "walk", "live", "smooth", "floors",
              "pt live", "pt smth", "floors", "live vs", "1s liv", "2s liv", "1s smo", "2s smo");
  std::vector<import::WalkScore> live, smoothed, base_live, base_smoothed;
  SigmaShares live_shares, smoothed_shares;
  auto row = [](const char* walk, const import::ScoreSummary& l, const import::ScoreSummary& s,
                const import::ScoreSummary& bl, const import::ScoreSummary& bs, const SigmaShares& ls,
                const SigmaShares& ss) {
    std::printf("%-10s %7.2f %7.2f %5.0f%% | %7.2f %7.2f %5.0f%% | %+7.1f%% | %5.0f%% %5.0f%% %5.0f%% %5.0f%%\n", walk,
                l.p75_m, s.p75_m, 100.0 * l.floor_hit_rate, bl.p75_m, bs.p75_m, 100.0 * bl.floor_hit_rate,
                percent_change(l.p75_m, bl.p75_m), 100.0 * ls.share_1sigma(), 100.0 * ls.share_2sigma(),
                100.0 * ss.share_1sigma(), 100.0 * ss.share_2sigma());
  };
  for (std::size_t i = 0; i < results.size() && i < base.size(); ++i) {
    const LogEvalResult& r = results[i];
    const LogEvalResult& b = base[i];
    row(short_name(r.name).c_str(), r.live_score.summary, r.smoothed_score.summary, b.live_score.summary,
        b.smoothed_score.summary, r.live_shares, r.smoothed_shares);
    live.push_back(r.live_score);
    smoothed.push_back(r.smoothed_score);
    base_live.push_back(b.live_score);
    base_smoothed.push_back(b.smoothed_score);
    live_shares += r.live_shares;
    smoothed_shares += r.smoothed_shares;
  }
  row("pooled", import::pool(live), import::pool(smoothed), import::pool(base_live), import::pool(base_smoothed),
      live_shares, smoothed_shares);
}

/// The situations the prefilter reported per walk, in epochs.
void print_situations(const std::vector<LogEvalResult>& results, const std::string& prefilter) {
  std::printf("\nsituations (%s), epochs from the first landmark on\n", prefilter.c_str());
  std::printf("%-10s %7s %10s %10s %11s %9s %8s %7s %5s %14s %13s\n", "walk", "epochs", "standstill", "no GNSS",
              "little GNSS", "magnetic", "running", "stairs", "lift", "between floors", "floor changes");
  SituationCounts all;
  auto row = [](const char* walk, const SituationCounts& c) {
    const std::string changes = std::to_string(c.floor_changes_seen) + " of " + std::to_string(c.floor_changes);
    std::printf("%-10s %7zu %10zu %10zu %11zu %9zu %8zu %7zu %5zu %14zu %13s\n", walk, c.epochs, c.standstill,
                c.gnss_none, c.gnss_little, c.magnetic, c.running, c.stairs, c.lift, c.vertical_between_floors,
                changes.c_str());
  };
  for (const LogEvalResult& r : results) {
    row(short_name(r.name).c_str(), r.situations);
    all += r.situations;
  }
  row("all", all);
  std::printf(
      "lift: elevator or escalator; between floors: the stairs and lift epochs that lie between two consecutive\n"
      "landmarks on different floors; floor changes: such landmark pairs with a stairs or lift epoch between them\n");
}

/// Writes the HTML report, one plot per walk; false with error on failure.
bool write_report(const std::filesystem::path& report_path, const std::vector<LogEvalResult>& results,
                  const PooledScores& pooled, const LogEvalOptions& opt, const engine::Prefilter& prefilter,
                  std::string& error) {
  std::vector<import::WalkReport> walks;
  for (const LogEvalResult& r : results) {
    import::WalkReport w;
    w.name = r.name;
    w.subtitle = r.phone.manufacturer + " " + r.phone.model + ", " + std::to_string(r.epochs) +
                 " epochs, GNSS fixes used " + std::to_string(r.fixes_used) + "/" + std::to_string(r.fixes_offered);
    w.landmarks = r.landmarks;
    w.gnss = r.gnss;
    w.gnss_rejected = r.gnss_rejected;
    w.estimate = to_estimate_rows(r.live);
    w.errors = r.live_score.errors;
    w.tracks.push_back({"RTS smoothed", "#d62728", to_estimate_rows(r.smoothed), false});
    w.tracks.push_back({"steps + heading", "#2ca02c", r.pdr_baseline, true});
    w.scores = {{"live filter", r.live_score.summary},
                {"RTS smoothed", r.smoothed_score.summary},
                {"raw GNSS", r.gnss_score.summary},
                {"steps + heading", r.pdr_score.summary}};
    walks.push_back(std::move(w));
  }
  import::ReportOptions ro;
  ro.title = "WiKaF evaluation on recorded smartphone walks";
  ro.intro = std::string("Model ") + engine::to_string(opt.motion_model) + ", prefilter " + prefilter.name() +
             ", device profile " + engine::to_string(opt.profile) +
             ". Score: 75th percentile of horizontal error + 15 m x floor error at the landmarks after the first "
             "(the first landmark is the given start).";
  ro.citation = ipin2023_citation();
  ro.pooled = {{"live filter", pooled.live},
               {"RTS smoothed", pooled.smoothed},
               {"raw GNSS", pooled.gnss},
               {"steps + heading", pooled.pdr}};
  return import::write_html_report(report_path, walks, ro, &error);
}

}  // namespace

int cmd_eval_logs(const EvalArguments& args) {
  if (args.help_logs) {
    std::fputs(kEvalLogsHelp, stdout);
    std::fputs(args.help.c_str(), stdout);
    return 0;
  }
  LogEvalOptions opt;
  if (const auto status = log_options(args, opt)) return *status;
  std::string error;
  const std::string prefilter_name = args.prefilter.empty() ? default_prefilter_name() : args.prefilter;
  auto prefilter = make_prefilter(prefilter_name, args.rules, error);
  if (!prefilter) {
    std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
    return 1;
  }
  const std::filesystem::path out_dir = args.out_dir;
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec || !std::filesystem::is_directory(out_dir)) {
    std::fprintf(stderr, "wikaf eval: cannot create the output directory '%s'\n", out_dir.string().c_str());
    return 1;
  }
  const std::filesystem::path report_path = args.report.empty() ? (out_dir / "eval-report.html").string() : args.report;
  bool failed = false;
  const std::vector<LogEvalResult> results = evaluate_logs(args.logs, *prefilter, opt, out_dir, failed);
  if (results.empty()) return 1;
  const PooledScores pooled = print_scores(results, opt, *prefilter);
  if (prefilter->name() != "pass-through") {
    // The same walks with innovation gating alone: what the prefilter wins.
    const engine::PassThroughPrefilter pass_through;
    std::vector<LogEvalResult> base;
    for (const std::string& path : args.logs)
      if (std::optional<LogEvalResult> r = evaluate_log(path, pass_through, opt, error)) base.push_back(std::move(*r));
    if (base.size() == results.size()) print_comparison(results, base, prefilter->name());
  }
  print_situations(results, prefilter->name());
  std::printf("\n%s\n", ipin2023_citation());
  if (!write_report(report_path, results, pooled, opt, *prefilter, error)) {
    std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
    return 1;
  }
  std::printf("report: %s\n", report_path.string().c_str());
  return failed ? 1 : 0;
}

}  // namespace wikaf::app
