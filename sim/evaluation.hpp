#pragma once
// Evaluation of the engine on simulated scenarios: per report section r.m.s. of the filtered (and
// smoothed) track, filter consistency (NEES), overshoot after turns, and how the readings that the
// simulator disturbed on purpose were judged. Pure computation.
#include <cstdint>
#include <string>
#include <vector>

#include "sim/ideal_filter.hpp"
#include "engine/prefilter.hpp"
#include "engine/session.hpp"
#include "sim/simulator.hpp"

namespace wikaf::engine {

struct ScenarioEvalOptions {
  int seeds = 20;
  std::uint64_t first_seed = 1;
  SessionOptions session{};
  SimulationOptions simulation{};
  double corner_window_m = 20.0;        ///< overshoot: look this far past each turn
  double gnss_jump_threshold_m = 15.0;  ///< injected jumps at least this large count as outliers
  double compass_disturbance_threshold_rad = 15.0 * kRadPerGon;
  /// Compute the columns that depend on neither the model nor the prefilter (raw_gnss_a_rms_m,
  /// ideal_rms_m; NaN when off): one evaluation of a set over the same seeds is enough.
  bool reference_columns = true;
};

struct SectionResult {
  std::string name;
  std::string paper_gnss;
  double paper_rms_m = 0.0;
  double rms_m = 0.0;           ///< live filter, horizontal r.m.s. over all seeds
  double smoothed_rms_m = 0.0;  ///< RTS smoother
  /// The fixes of GNSS receiver A (slot 0) as delivered, outliers included: what the section
  /// offers without a filter (NaN where it delivered none).
  double raw_gnss_a_rms_m = 0.0;
  /// The ideal causal filter (ideal_filter.hpp): what a filter that knew the GNSS error model and
  /// the walked path but for the a priori scale and heading errors reaches.
  double ideal_rms_m = 0.0;
  int samples = 0;
};

struct ReadingCounts {
  long outliers = 0, outliers_caught = 0;  ///< caught = rejected, down-weighted or gated
  long clean = 0, clean_rejected = 0;      ///< rejected = prefilter rejection or gated
  long clean_downweighted = 0;             ///< clean readings the prefilter down-weighted (and the filter used)
};

struct ScenarioEvaluation {
  MotionModelKind model = MotionModelKind::causal;
  std::string prefilter;
  int seeds = 0;
  std::vector<SectionResult> sections;
  double walk_rms_m = 0.0;
  double walk_smoothed_rms_m = 0.0;
  double mean_sigma_m = 0.0;  ///< mean reported 1-sigma radius
  double anees = 0.0;         ///< mean over epochs of the per-epoch NEES averaged over seeds (2 dof)
  double nees_band_low = 0.0, nees_band_high = 0.0;  ///< 95 % band of the per-epoch average
  double fraction_epochs_in_band = 0.0;
  double corner_cross_track_mean_m = 0.0;  ///< mean over turns and seeds of the max cross-track error
  double corner_cross_track_max_m = 0.0;
  int resets = 0;
  ReadingCounts gnss, compass;
};

/// A prefilter that knows the simulator's truth: it rejects exactly the readings the simulator
/// disturbed (GNSS jumps and compass disturbances at or above the thresholds it is made with) and
/// decides the rest as the pass-through does: what perfect detection by rejection gives on a
/// scenario (`wikaf eval --prefilter oracle`). It is not the best any prefilter could do: with
/// model (a) a down-weighted disturbed compass carries heading that a rejection throws away.
/// evaluate_scenario shows it each epoch's truth before the epoch is processed; it serves one
/// evaluation at a time, on one thread, and judges like the pass-through anywhere else.
class OraclePrefilter final : public Prefilter {
 public:
  OraclePrefilter(double gnss_jump_threshold_m, double compass_disturbance_threshold_rad)
      : gnss_jump_m_(gnss_jump_threshold_m), compass_rad_(compass_disturbance_threshold_rad) {}
  PrefilterOutput assess(const PrefilterInput& in) const override;
  std::string name() const override { return "oracle"; }
  bool reads_prediction() const override { return false; }
  /// The truth of the epoch about to be assessed (null: judge like the pass-through).
  void show(const SimTruth* truth) const { truth_ = truth; }

 private:
  double gnss_jump_m_, compass_rad_;
  mutable const SimTruth* truth_ = nullptr;
};

ScenarioEvaluation evaluate_scenario(const Scenario& scenario, const Prefilter& prefilter,
                                     const ScenarioEvalOptions& options);

/// The a priori unknowns of the ideal filter in a session's terms: its step-scale sigma (0 when
/// the scale is held) and the heading sigma that the compasses' mounting-offset sigmas leave when
/// combined (each compass an independent look at the heading).
IdealFilterOptions ideal_filter_options(const SessionOptions& session);

/// Horizontal error of an estimate against the truth, m.
double horizontal_error_m(const Estimate& e, const SimTruth& t);

}  // namespace wikaf::engine
