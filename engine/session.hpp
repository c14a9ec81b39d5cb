#pragma once
// One walker's positioning session: the per-epoch pipeline
//   project GNSS -> predict -> prefilter -> updaters (anchor, GNSS, compass, steps) -> bounds ->
//   smoother history -> floor -> estimate.
// Each sensor's update is its own updater (update_anchor, update_gnss, update_compass,
// update_steps, update_floor); Ekf is the only code that changes x and P.
// Pure computation: no I/O, no clocks, no threads; time comes in the epochs.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "engine/ekf.hpp"
#include "engine/epoch.hpp"
#include "engine/estimate.hpp"
#include "engine/floor_tracker.hpp"
#include "engine/local_frame.hpp"
#include "engine/motion_models.hpp"
#include "engine/prefilter.hpp"
#include "engine/state.hpp"
#include "engine/stochastic_model.hpp"
#include "engine/update_gnss.hpp"
#include "engine/units.hpp"

namespace wikaf::engine {

/// Random walk of a gyroscope's rate bias (its slow change with temperature), rad^2/s^3: about
/// 0.02 deg/s in 100 s.
inline constexpr double kRateBiasDriftRad2PerS3 = 1e-9;

struct SessionOptions {
  MotionModelKind motion_model = MotionModelKind::causal;
  StochasticModel stochastic = paper_table1_model();
  MotionNoiseOptions motion_noise{};
  EkfOptions ekf{};
  int control_compass = 0;              ///< model (b): compass whose turn is the control input
  double unknown_turn_sigma_rad = 0.5;  ///< model (b): turn sigma when the control compass is missing
  double gate_probability = 0.999;      ///< chi-square innovation gate (0 = no gate)
  int gap_escape_rejections = 5;        ///< mutually consistent gated fixes in a row before the
                                        ///< position is re-opened (the time-gap escape)
  double fused_window_s = 3.0;          ///< "fused" while a position update is this recent
  double initial_speed_sigma_mps = 1.0;
  double initial_heading_sigma_rad = gon_to_rad(30.0);  ///< heading from a compass at start
  double standstill_speed_sigma_mps = 0.02;
  bool estimate_step_scale = true;         ///< learn the step-length scale (else held at 1)
  bool model_compass_lag = true;           ///< a low-pass state for each compass with lag_s > 0
  bool model_magnetic_disturbance = true;  ///< a disturbance state when stochastic.magnetic.modelled()
  bool keep_history = false;               ///< keep what the RTS smoother needs
  std::optional<GeoPoint> origin;          ///< local frame origin (default: first anchor or fix)
  bool track_floor = true;                 ///< run the barometric floor tracker
  FloorTrackerOptions floor{};             ///< building levels, characteristic, default floor height
};

/// One filter step kept for the RTS smoother.
struct FilterStep {
  double t_s = 0.0;
  int segment = 0;  ///< increases at every (re)initialisation
  StateVector x_pred, x_filt;
  StateMatrix P_pred, P_filt;
  StateMatrix F;  ///< transition Jacobian from the previous step
};

/// Writes state x with covariance P into est: its position (local, and geographic in `frame`), the
/// position's covariance and 1-sigma radius, heading and walked speed with their sigmas. Every
/// other member stays as it was. The live estimate and the smoothed one alike.
void set_estimate_state(Estimate& est, const StateVector& x, const StateMatrix& P, const StateLayout& s,
                        const LocalFrame& frame);

class Session {
 public:
  Session(SessionOptions options, const Prefilter& prefilter);

  /// Processes one epoch. Epochs must come in time order; an epoch older than the last one is
  /// answered with flag TIME_BACKWARDS and changes nothing.
  Estimate process(const Epoch& epoch);

  /// Judges the following epochs with another prefilter (a rule-base swap at an epoch boundary).
  /// The prefilter must outlive its use by this session; the filter state is kept.
  void set_prefilter(const Prefilter& prefilter) { prefilter_ = &prefilter; }
  /// With `on`, each process() keeps its prefilter decisions as bytes (prefilter_record) for
  /// last_decisions(). Not an option and not in a checkpoint: it changes no estimate.
  void record_decisions(bool on) { record_decisions_ = on; }
  /// The last process()'s decisions (record_decisions on); empty where that epoch asked the
  /// prefilter nothing (a time that goes backwards or is not a number).
  const std::string& last_decisions() const { return last_decisions_; }
  /// last_decisions() handed over: a live session holds no record between its epochs.
  std::string take_last_decisions() { return std::exchange(last_decisions_, std::string()); }
  const Prefilter& prefilter() const { return *prefilter_; }

  const SessionOptions& options() const { return opt_; }
  const StateLayout& layout() const { return layout_; }
  const Ekf& filter() const { return ekf_; }
  const SessionKnowledge& knowledge() const { return know_; }
  const std::optional<LocalFrame>& frame() const { return frame_; }
  const std::vector<FilterStep>& history() const { return history_; }
  /// Room for `epochs` more smoother steps (keep_history), so that a replay of a known length
  /// grows the history once instead of copying it at every doubling (a step is about 5.6 KB).
  void reserve_history(std::size_t epochs) {
    if (opt_.keep_history) history_.reserve(history_.size() + epochs);
  }
  const FloorTracker& floor_tracker() const { return floor_tracker_; }
  int resets() const { return resets_; }
  /// Physical bounds of the states (radial acceleration, speed, step scale).
  const std::vector<StateBound>& state_bounds() const { return bounds_; }

 private:
  friend class SessionStateCodec;  ///< engine/session_state.cpp reads and restores every member
  struct PredictionStep {
    StateVector x;
    StateMatrix F, Q;
  };
  /// control: u_rad is a measured turn of the control compass (which then carries the change of
  /// the magnetic disturbance too), not a stand-in for an unknown one.
  /// steps: this epoch carries a step count to measure the step speed with (else the scale is
  /// held, see from_walked_speed).
  PredictionStep predict_step(double dt_s, double u_rad, double u_sigma_rad, bool control, bool steps) const;
  /// One epoch's work between the steps of process().
  struct EpochPass {
    double dt_s = 0.0;                        ///< since the previous epoch, s (0 for the first)
    std::vector<LocalFix> fixes;              ///< the epoch's fixes in the local frame
    const CompassReading* control = nullptr;  ///< model (b): the control compass's reading
    double u_rad = 0.0;                       ///< its turn since the previous epoch, rad
    double u_sigma_rad = 0.0;                 ///< the turn's sigma from the profile, rad
    bool u_known = false;                     ///< a previous control reading to form the turn
    bool steps_counted = false;               ///< a step count difference in this epoch
    bool steps_measured = false;              ///< ... and not on stairs: the scale is coupled
    std::optional<PredictionStep> step;
    PrefilterOutput verdicts;
    bool fresh = false;  ///< the filter was initialised in this epoch
    StateVector x_pred;  ///< the prediction (kept for the smoother only)
    StateMatrix P_pred, F_total;
    double escape_inflation_m2 = 0.0;  ///< position variance the gap escape added, m^2
  };
  void ensure_frame(const Epoch& epoch);
  std::vector<LocalFix> project_fixes(const Epoch& epoch) const;
  void track_compass_lag(const Epoch& epoch, double dt_s);
  Prediction predict_tentatively(const Epoch& epoch, EpochPass& pass) const;
  void finalise_prediction(EpochPass& pass, Estimate& est);
  void apply_updates(const Epoch& epoch, EpochPass& pass, Estimate& est);
  void enforce_bounds_and_health(Estimate& est);
  void record_history(const Epoch& epoch, const EpochPass& pass);
  void remember(const Epoch& epoch, const EpochPass& pass);
  void set_mode(const Epoch& epoch, const EpochPass& pass, Estimate& est) const;
  void initialise(const Epoch& epoch, const std::vector<LocalFix>& fixes, const PrefilterOutput& verdicts,
                  Estimate& est);
  void fill_estimate(Estimate& est) const;
  Prediction make_prediction(const StateVector& x, const StateMatrix& P) const;

  SessionOptions opt_;
  const Prefilter* prefilter_;
  StateLayout layout_;
  Ekf ekf_;
  std::optional<LocalFrame> frame_;
  SessionKnowledge know_;
  std::optional<double> last_control_azimuth_rad_;  ///< the control compass in the previous epoch
  int init_fix_receiver_ = -1;                      ///< the fix that initialised the filter in this epoch (not reused)
  int init_compass_ = -1;                           ///< the compass that gave the initial heading in this epoch
  GnssUpdater gnss_;                                ///< the GNSS updater with its gap-escape memory
  std::optional<double> last_t_s_;
  double last_position_update_t_s_ = -1e300;
  AugmentedNoise aug_noise_;
  FloorTracker floor_tracker_;
  std::vector<StateBound> bounds_;
  std::vector<FilterStep> history_;
  int segment_ = 0;
  int resets_ = 0;
  bool record_decisions_ = false;
  std::string last_decisions_;
};

}  // namespace wikaf::engine
