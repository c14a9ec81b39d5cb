#pragma once
// GNSS updater: one receiver's fix pulls the position (and that receiver's error state), with the
// innovation gate and the time-gap escape.
//   reads:  the fix in the local frame, the prefilter's decision (verdict, sigma), the receiver's
//           profile (accuracy scale and floor, white noise), the gate probability
//   writes: x and P through Ekf::update (GnssPositionMeasurement) and, on a gap escape,
//           Ekf::inflate of the position; its own gap-escape memory; the session knowledge of the
//           receiver (rejections in a row, last fix, last accepted fix); flags GNSS_GATED and
//           GNSS_GATE_ESCAPE with their reasons
//   answers: the "gnss[r]" reading outcome, the receiver's stationary error sigma for this fix's
//           class (for AugmentedNoise) and the position variance the escape added
//
// The time-gap escape: a fix the gate refuses is compared with the receiver's previous refused one.
// A multipath jump does not last; a stream of refused fixes that agree with each other (the same
// innovation again and again) means the filter has drifted. After `rejections` such fixes in a
// row the position is re-opened (its variance raised by the squared innovation) and the fix is
// tried again, so that a consistent stream cannot be locked out.
#include <array>
#include <optional>

#include "engine/ekf.hpp"
#include "engine/estimate.hpp"
#include "engine/prefilter.hpp"
#include "engine/state.hpp"
#include "engine/stochastic_model.hpp"

namespace wikaf::engine {

/// Refused fixes further apart than this never agree, s.
inline constexpr double kGapEscapeMaxGapS = 30.0;

/// The gap escape's memory: per receiver, the gated fixes in a row that agree with each other.
class GapEscape {
 public:
  /// rejections: agreeing refused fixes in a row that re-open the position (SessionOptions).
  explicit GapEscape(int rejections) : rejections_(rejections) {}

  /// A fix of `receiver` was refused by the gate at t_s with innovation (east, north), m;
  /// white_variance_m2 is the fix's white-noise variance per axis, m^2. It agrees with the
  /// previous refused fix when that one is at most kGapEscapeMaxGapS old and the innovations
  /// differ by at most 3 sqrt(2) white sigma + 0.3 m/s x gap + 1 m. Returns true when this makes
  /// `rejections` agreeing refusals in a row: the position is to be re-opened.
  bool refused(int receiver, double t_s, double innovation_east_m, double innovation_north_m, double white_variance_m2);
  /// A fix of `receiver` was applied: the count starts again.
  void applied(int receiver) { consistent_[receiver] = 0; }
  /// Agreeing refused fixes in a row of `receiver`.
  int consistent_refusals(int receiver) const { return consistent_[receiver]; }

 private:
  friend class SessionStateCodec;  ///< engine/session_state.cpp reads and restores every member
  int rejections_;
  std::array<int, kSensorSlots> consistent_{};
  std::array<std::array<double, 2>, kSensorSlots> last_innovation_m_{};
  std::array<double, kSensorSlots> last_t_s_{};
};

struct GnssUpdate {
  ReadingOutcome outcome;
  /// The receiver's stationary error sigma per axis for this fix's class, m (AugmentedNoise::
  /// gnss_bias_sigma_m); set when the fix was offered to the filter.
  std::optional<double> bias_sigma_m;
  double escape_inflation_m2 = 0.0;  ///< variance added to each position axis by the escape, m^2
};

class GnssUpdater {
 public:
  explicit GnssUpdater(int gap_escape_rejections) : escape_(gap_escape_rejections) {}

  /// Updates the filter with one fix (the filter must be initialised). A fix the prefilter
  /// rejected, or one without a positive sigma, is not offered; it counts as a rejection.
  /// gate_probability <= 0: no gate.
  GnssUpdate update(Ekf& ekf, const StateLayout& layout, const LocalFix& fix, const ReadingDecision& decision,
                    const GnssReceiverProfile& profile, double t_s, double gate_probability, SessionKnowledge& know,
                    Estimate& est);

  const GapEscape& gap_escape() const { return escape_; }

 private:
  friend class SessionStateCodec;  ///< engine/session_state.cpp reads and restores every member
  GapEscape escape_;
};

}  // namespace wikaf::engine
