#pragma once
// The prefilter interface: before the Kalman filter, every epoch is judged reading by reading
// (accept, down-weight with a larger sigma, reject), the situation is classified and the sigmas
// for this epoch are chosen. Implementations: PassThroughPrefilter (here) and the CLIPS knowledge
// base (engine/clips). A Prefilter holds no per-session state: everything a rule needs about the
// session's past comes in PrefilterInput::context, so one instance serves many sessions and
// assess() must be safe to call from several threads at once.
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "engine/epoch.hpp"
#include "engine/stochastic_model.hpp"

namespace wikaf::engine {

enum class Verdict { accept, downweight, reject };
const char* to_string(Verdict v);

/// Decision on one reading. The unit of sigma depends on the reading: GNSS per-axis metres,
/// compass radians, pressure metres of height, steps metres per second of speed.
struct ReadingDecision {
  Verdict verdict = Verdict::accept;
  double sigma = 0.0;
};

enum class GnssClass { very_good, good, little, none };
const char* to_string(GnssClass c);
enum class Gait { standing, walking, running };
const char* to_string(Gait g);
/// How the height changes: on a level, on stairs (steps while the barometric height changes), in an
/// elevator (no steps, fast) or on an escalator (no steps, at walking-stairs speed).
enum class Vertical { level, stairs, elevator, escalator };
const char* to_string(Vertical v);

struct Situation {
  GnssClass gnss_class = GnssClass::none;
  bool magnetic_disturbance = false;
  bool standstill = false;
  Gait gait = Gait::walking;
  Vertical vertical = Vertical::level;
};

/// Why a reading was judged as it was: a stable code, the rule that decided, words for a person.
struct Reason {
  std::string code;     ///< stable, e.g. "GNSS_JUMP"
  std::string rule;     ///< the rule (or check) that fired
  std::string reading;  ///< e.g. "gnss[0]", "compass[1]", "steps", "epoch"
  std::string text;     ///< explanation in words
};

/// A GNSS fix projected into the session's local plane.
struct LocalFix {
  int receiver = 0;
  double y_east_m = 0.0;
  double x_north_m = 0.0;
  double accuracy_m = 0.0;  ///< reported (or profile default) horizontal 1-sigma, m
};

/// What one receiver should read according to the filter: the EKF's h(x), the position plus the
/// receiver's bias states, and that prediction's covariance, m^2 (east y, north x).
struct GnssPrediction {
  bool valid = false;  ///< false: no bias states (the position alone stands for h(x))
  double y_east_m = 0.0, x_north_m = 0.0;
  double cov_yy_m2 = 0.0, cov_yx_m2 = 0.0, cov_xx_m2 = 0.0;
};

/// The filter's prediction for this epoch's time, before any update.
struct Prediction {
  bool valid = false;  ///< false before the filter is initialised
  double y_east_m = 0.0;
  double x_north_m = 0.0;
  double cov_yy_m2 = 0.0, cov_yx_m2 = 0.0, cov_xx_m2 = 0.0;
  double heading_rad = 0.0;
  double heading_sigma_rad = 0.0;
  double speed_mps = 0.0;
  double speed_sigma_mps = 0.0;
  std::array<double, kSensorSlots> compass_offset_rad{};  ///< learned mounting offsets
  std::array<double, kSensorSlots> compass_offset_sigma_rad{};
  /// What each compass should read now according to the filter (heading, or for a sluggish
  /// compass its low-pass state, plus the mounting offset), and the 1-sigma of that prediction
  /// (without the reading's own noise): the innovation test of a compass reading.
  std::array<double, kSensorSlots> compass_predicted_rad{};
  std::array<double, kSensorSlots> compass_predicted_sigma_rad{};
  std::array<GnssPrediction, kSensorSlots> gnss{};  ///< per receiver slot
};

/// Per-session knowledge kept by the C++ session and handed to the prefilter with each epoch.
struct SessionKnowledge {
  struct Fix {
    bool valid = false;
    double t_s = 0.0, y_east_m = 0.0, x_north_m = 0.0;
  };
  std::array<Fix, kSensorSlots> last_accepted_fix{};  ///< last accepted fix per receiver
  std::array<Fix, kSensorSlots> last_fix{};           ///< last fix seen (accepted or not)
  std::array<int, kSensorSlots> consecutive_gnss_rejections{};
  std::array<std::optional<double>, kSensorSlots> last_compass_rad{};
  std::array<std::optional<double>, kSensorSlots> last_pressure_hpa{};
  /// Expected error of each low-pass compass after recent turns, rad: the turns the fast compass
  /// saw (beyond its noise), decaying with the slow compass's time constant. Set by the session
  /// for the current epoch before the prefilter runs.
  std::array<double, kSensorSlots> compass_lag_error_rad{};
  std::optional<double> reference_pressure_hpa;  ///< floor tracker's reference
  /// The floor tracker's vertical speed averaged over about 2 s (FloorEstimate::
  /// vertical_speed_average_mps) after the previous epoch, m/s, up positive; unset before a
  /// barometer reading was fused.
  std::optional<double> vertical_speed_mps;
  /// The previous epoch's vertical situation was stairs: the prediction holds the step-length
  /// scale (a step's length there is the stair's going, which says nothing of the walker's).
  bool on_stairs = false;
  std::optional<std::int64_t> last_step_count;
  double last_step_t_s = 0.0;
  /// Time of the last epoch that carried a step count (unset: taken as the previous epoch).
  std::optional<double> last_step_count_t_s;
  double last_epoch_t_s = 0.0;
  std::int64_t epochs_seen = 0;
};

/// The time a step count difference spans: since the last epoch that carried a count, which is
/// longer than the epoch's dt where epochs without one came between (an event-driven pedometer, a
/// client that sends the count now and then). Only meaningful when k.last_step_count is set.
inline double step_count_span_s(double t_s, double dt_s, const SessionKnowledge& k) {
  return k.last_step_count_t_s && t_s - *k.last_step_count_t_s > dt_s ? t_s - *k.last_step_count_t_s : dt_s;
}

struct PrefilterInput {
  const Epoch& epoch;
  /// epoch.gnss projected; fixes that cannot be projected (no frame yet, non-finite, bad slot) are
  /// left out, so match them to epoch.gnss by receiver, not by position.
  const std::vector<LocalFix>& gnss_local;
  const Prediction& prediction;
  const SessionKnowledge& context;
  const StochasticModel& model;
  double dt_s;  ///< time since the previous epoch (0 for the first)
};

struct PrefilterOutput {
  std::array<ReadingDecision, kSensorSlots> gnss{};      ///< indexed by receiver slot
  std::array<ReadingDecision, kSensorSlots> compass{};   ///< indexed by compass slot
  std::array<ReadingDecision, kSensorSlots> pressure{};  ///< indexed by barometer slot
  ReadingDecision steps{};
  Situation situation{};
  std::vector<std::string> flags;  ///< stable quality codes
  std::vector<Reason> reasons;     ///< the explanation
};

class Prefilter {
 public:
  virtual ~Prefilter() = default;
  /// Judges one epoch. Must not keep state between calls; thread-safe.
  virtual PrefilterOutput assess(const PrefilterInput& in) const = 0;
  virtual std::string name() const = 0;
  /// False if assess never reads in.prediction: the session then leaves it empty and saves the
  /// predicted covariance, F P F' + Q (about 14 % of an epoch's instructions).
  virtual bool reads_prediction() const { return true; }
};

/// The a priori decisions every prefilter starts from: all readings accepted with the sigmas of
/// the stochastic model (GNSS from the reported accuracy, floored by the profile), the GNSS class
/// from the best reported accuracy, standstill from an unchanged step count.
PrefilterOutput default_decisions(const PrefilterInput& in);

/// Accepts everything with default_decisions' sigmas. Outliers are left to the filter's gate.
class PassThroughPrefilter final : public Prefilter {
 public:
  PrefilterOutput assess(const PrefilterInput& in) const override { return default_decisions(in); }
  std::string name() const override { return "pass-through"; }
  bool reads_prediction() const override { return false; }  // default_decisions does not
};

}  // namespace wikaf::engine
