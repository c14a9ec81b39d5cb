#include "sim/rules_compare.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "sim/evaluation.hpp"

namespace wikaf::app {

RuleComparison compare_rule_bases(const engine::Prefilter& current, const engine::Prefilter& candidate,
                                  const std::vector<ReplayWalk>& walks, const engine::SessionOptions& options,
                                  std::size_t max_listed) {
  RuleComparison out;
  double sum_current = 0.0, sum_candidate = 0.0;
  std::size_t with_truth = 0;
  for (const ReplayWalk& walk : walks) {
    engine::Session a(options, current), b(options, candidate);
    WalkComparison w;
    w.name = walk.name;
    w.epochs = walk.epochs.size();
    double walk_current = 0.0, walk_candidate = 0.0, diff_sum = 0.0;
    std::size_t walk_truth = 0, both_valid = 0;
    for (std::size_t i = 0; i < walk.epochs.size(); ++i) {
      const engine::Estimate ea = a.process(walk.epochs[i]);
      const engine::Estimate eb = b.process(walk.epochs[i]);
      std::map<std::string, const engine::ReadingOutcome*> by_reading;
      for (const auto& r : eb.readings) by_reading[r.reading] = &r;
      for (const auto& r : ea.readings) {
        ++w.readings;
        auto it = by_reading.find(r.reading);
        if (it == by_reading.end() || it->second->verdict == r.verdict) continue;
        ++w.changed;
        if (out.changes.size() < max_listed) {
          VerdictChange c{walk.name, i, walk.epochs[i].t_s, r.reading, r.verdict, it->second->verdict, ""};
          for (const auto& reason : eb.reasons)
            if (reason.reading == r.reading) c.candidate_codes += (c.candidate_codes.empty() ? "" : ",") + reason.code;
          out.changes.push_back(std::move(c));
        }
      }
      if (ea.valid && eb.valid) {
        const double d = std::hypot(ea.y_east_m - eb.y_east_m, ea.x_north_m - eb.x_north_m);
        diff_sum += d;
        w.track_difference_max_m = std::max(w.track_difference_max_m, d);
        ++both_valid;
        if (i < walk.truth.size()) {
          walk_current += std::pow(engine::horizontal_error_m(ea, walk.truth[i]), 2);
          walk_candidate += std::pow(engine::horizontal_error_m(eb, walk.truth[i]), 2);
          ++walk_truth;
        }
      }
    }
    if (both_valid) w.track_difference_mean_m = diff_sum / static_cast<double>(both_valid);
    if (walk_truth) {
      w.current_rms_m = std::sqrt(walk_current / static_cast<double>(walk_truth));
      w.candidate_rms_m = std::sqrt(walk_candidate / static_cast<double>(walk_truth));
      sum_current += walk_current;
      sum_candidate += walk_candidate;
      with_truth += walk_truth;
    }
    out.readings += w.readings;
    out.changed += w.changed;
    out.walks.push_back(std::move(w));
  }
  if (with_truth) {
    out.current_rms_m = std::sqrt(sum_current / static_cast<double>(with_truth));
    out.candidate_rms_m = std::sqrt(sum_candidate / static_cast<double>(with_truth));
  }
  return out;
}

std::string comparison_text(const RuleComparison& c) {
  std::string o;
  char line[512];
  std::snprintf(line, sizeof line, "%-28s %7s %9s %8s %12s %12s %11s %10s\n", "walk", "epochs", "readings", "changed",
                "current r.m.s.", "candidate", "apart mean", "apart max");
  o += line;
  const auto metres = [](const std::optional<double>& v) {
    char b[32];
    if (v)
      std::snprintf(b, sizeof b, "%.2f m", *v);
    else
      std::snprintf(b, sizeof b, "-");
    return std::string(b);
  };
  for (const auto& w : c.walks) {
    std::snprintf(line, sizeof line, "%-28s %7zu %9zu %8zu %14s %12s %9.2f m %8.2f m\n", w.name.c_str(), w.epochs,
                  w.readings, w.changed, metres(w.current_rms_m).c_str(), metres(w.candidate_rms_m).c_str(),
                  w.track_difference_mean_m, w.track_difference_max_m);
    o += line;
  }
  if (!c.changes.empty()) {
    o += "\nverdicts that changed";
    o += c.changes.size() < c.changed ? " (the first " + std::to_string(c.changes.size()) + ")" : std::string();
    o += ":\n";
    for (const auto& ch : c.changes) {
      std::snprintf(line, sizeof line, "  %-26s epoch %5zu  t %9.1f s  %-11s %-10s -> %-10s %s\n", ch.walk.c_str(),
                    ch.epoch_index, ch.t_s, ch.reading.c_str(), engine::to_string(ch.current),
                    engine::to_string(ch.candidate), ch.candidate_codes.c_str());
      o += line;
    }
  }
  std::snprintf(line, sizeof line, "\n%zu of %zu verdicts changed (%.2f %%)", c.changed, c.readings,
                c.readings ? 100.0 * static_cast<double>(c.changed) / static_cast<double>(c.readings) : 0.0);
  o += line;
  if (c.current_rms_m && c.candidate_rms_m) {
    std::snprintf(line, sizeof line, "; horizontal r.m.s. %.2f m current, %.2f m candidate (%+.1f %%)",
                  *c.current_rms_m, *c.candidate_rms_m,
                  *c.current_rms_m > 0 ? 100.0 * (*c.candidate_rms_m / *c.current_rms_m - 1.0) : 0.0);
    o += line;
  }
  return o + "\n";
}

}  // namespace wikaf::app
