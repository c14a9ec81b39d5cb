#pragma once
// `wikaf eval LOG...`: recorded smartphone walks (GetSensorData logs, e.g. the IPIN 2023 Track 3
// dev set) through the in-process engine, scored with the competition's metric beside two
// baselines (raw GNSS, steps and heading alone). Deterministic: no clocks, no threads.
//
// Per log: parse -> adapt to epochs (the first landmark is the start anchor) -> engine::Session
// (local frame origin at the anchor, history kept for the RTS smoother; its own floor tracker gives
// the floor, known at the start from the anchor) -> rows (live filter and RTS-smoothed) -> landmark
// errors.
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "clients/import/getsensordata.hpp"
#include "clients/import/ipin_score.hpp"
#include "clients/import/phone_adapter.hpp"
#include "engine/device_profile.hpp"
#include "engine/prefilter.hpp"
#include "engine/session.hpp"

namespace wikaf::app {

struct LogEvalOptions {
  engine::MotionModelKind motion_model = engine::MotionModelKind::causal;
  engine::DeviceProfile profile = engine::DeviceProfile::phone;
  double epoch_rate_hz = 2.0;
  bool drop_no_satellite_fixes = false;  ///< drop SatInUse = 0 fixes in the adapter
};

/// One output row: the competition columns plus the filter's 1-sigma and mode.
struct TrackRow {
  double t_s = 0.0;
  double lat_deg = 0.0, lon_deg = 0.0;
  int floor = 0;
  double sigma_m = 0.0;
  std::string mode;
  double cov_ee_m2 = 0.0, cov_en_m2 = 0.0,
         cov_nn_m2 = 0.0;  ///< horizontal covariance (east, north), m^2; not in the CSV
};

/// How many landmarks lie within 1 and 2 sigma of the track: the squared Mahalanobis distance of the
/// horizontal error under the track's 2x2 covariance at or below 1 and 4. For an honest 2-D Gaussian
/// 39.3 % and 86.5 % (1 - exp(-d^2 / 2)).
struct SigmaShares {
  std::size_t landmarks = 0, within_1sigma = 0, within_2sigma = 0;
  double share_1sigma() const { return landmarks ? double(within_1sigma) / double(landmarks) : 0.0; }
  double share_2sigma() const { return landmarks ? double(within_2sigma) / double(landmarks) : 0.0; }
  SigmaShares& operator+=(const SigmaShares& o) {
    landmarks += o.landmarks;
    within_1sigma += o.within_1sigma;
    within_2sigma += o.within_2sigma;
    return *this;
  }
};

/// The shares of a track at the landmarks after the first: the error is the scored one (the track
/// interpolated at the landmark's time), the covariance that of the row nearest in time.
SigmaShares sigma_shares(const std::vector<TrackRow>& rows, const import::WalkScore& score,
                         const std::vector<import::Landmark>& landmarks);

/// The situations the prefilter reported, in epochs of the walk (from the first landmark on).
struct SituationCounts {
  std::size_t epochs = 0;
  std::size_t standstill = 0;  ///< Situation::standstill
  std::size_t gnss_none = 0;   ///< GNSS class none (no usable fix: indoors, or no receiver)
  std::size_t gnss_little = 0;
  std::size_t magnetic = 0;  ///< magnetic disturbance
  std::size_t running = 0;
  std::size_t stairs = 0;  ///< Vertical::stairs
  std::size_t lift = 0;    ///< Vertical::elevator or Vertical::escalator
  /// Of the stairs and lift epochs, those between two consecutive landmarks on different floors
  /// (where the walker must have changed floors; the rest lie between landmarks on one floor).
  std::size_t vertical_between_floors = 0;
  /// Consecutive landmark pairs on different floors, and those of them with a stairs or lift epoch
  /// in between: a floor change the situations saw.
  std::size_t floor_changes = 0;
  std::size_t floor_changes_seen = 0;
  SituationCounts& operator+=(const SituationCounts& o);
};

/// Per-epoch filter state for diagnosis (`<log>.trace.csv`).
struct TraceRow {
  double t_s = 0.0;
  double east_m = 0.0, north_m = 0.0, sigma_m = 0.0;
  double speed_mps = 0.0, speed_sigma_mps = 0.0;
  double heading_deg = 0.0, heading_sigma_deg = 0.0;
  double step_scale = 1.0;
  double offset_deg[2] = {0.0, 0.0};
  double rate_bias_dps = 0.0;  ///< the control gyroscope's rate bias state, deg/s (0 without one)
  double bias_e_m = 0.0, bias_n_m = 0.0;
  double bias_sigma_pred_m = 0.0, bias_sigma_m = 0.0;  ///< east bias 1-sigma before / after the epoch's updates
  std::optional<double> compass_deg[2];
  long long steps_in_epoch = 0;
  std::optional<double> step_length_m;
  bool standstill = false;
  std::string steps_status;  ///< the steps reading's update status ("" if none)
  std::string gnss_status;   ///< "" (no fix), "applied", "gated", "rejected", ...
  double gnss_accuracy_m = 0.0;
  double gnss_innovation_e_m = 0.0, gnss_innovation_n_m = 0.0;  ///< fix - predicted (pos + bias)
  double gnss_error_m = -1.0;  ///< fix vs. interpolated ground truth (-1 outside the landmarks)
  double est_error_m = -1.0;   ///< estimate vs. interpolated ground truth
  std::string mode;
};

struct LogEvalResult {
  std::string name;  ///< the log's file name without extension
  import::PhoneInfo phone;
  std::vector<import::Landmark> landmarks;
  std::vector<import::GnssSample> gnss;  ///< the log's fixes (deduplicated)
  std::vector<bool> gnss_rejected;       ///< per fix: put into an epoch and not used by the filter
  std::vector<TrackRow> live;            ///< one per epoch from the first landmark to the last
  std::vector<TrackRow> smoothed;
  std::vector<TraceRow> trace;
  std::vector<import::EstimateRow> gnss_baseline, pdr_baseline;
  import::WalkScore live_score, smoothed_score, gnss_score, pdr_score;
  SigmaShares live_shares, smoothed_shares;
  SituationCounts situations;
  std::size_t epochs = 0;
  std::size_t fixes_used = 0, fixes_offered = 0;
  int resets = 0;
  int floor_transitions = 0;  ///< floor changes the session detected from pressure (FLOOR_CHANGE)
};

/// Evaluates one log. nullopt (and error) when the log cannot be read or has no landmarks.
std::optional<LogEvalResult> evaluate_log(const std::filesystem::path& log_path, const engine::Prefilter& prefilter,
                                          const LogEvalOptions& options, std::string& error);

/// Writes rows as CSV: t,lat,lon,floor,sigma_m,mode. false (and error) if the file cannot be written.
bool write_track_csv(const std::filesystem::path& path, const std::vector<TrackRow>& rows, std::string& error);
bool write_trace_csv(const std::filesystem::path& path, const std::vector<TraceRow>& rows, std::string& error);

std::vector<import::EstimateRow> to_estimate_rows(const std::vector<TrackRow>& rows);

/// The log's name for output files: file name without its extension.
std::string log_name(const std::filesystem::path& log_path);

/// The data citation printed with the results.
const char* ipin2023_citation();

}  // namespace wikaf::app
