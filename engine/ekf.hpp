#pragma once
// The extended Kalman filter: the one component that mutates the state x and its covariance P.
// Joseph-form update, angle wrapping, NaN/inf rejection, R floored, chi-square innovation gate,
// covariance health checks.
#include "engine/measurement_models.hpp"
#include "engine/state.hpp"

namespace wikaf::engine {

/// Chi-square quantile for dof 1..3 at 95 %, 99 % or 99.9 % (spec section 8); other
/// probabilities round to the nearest of the three.
double chi2_quantile(int dof, double probability);

enum class UpdateStatus {
  applied,        ///< innovation passed the gate, state updated
  gated,          ///< innovation failed the chi-square gate, state unchanged
  invalid_input,  ///< z or R not finite (or R not positive), state unchanged
  unhealthy,      ///< the update would have produced a broken covariance, state unchanged
};
const char* to_string(UpdateStatus s);

struct UpdateResult {
  UpdateStatus status = UpdateStatus::invalid_input;
  double test_statistic = 0.0;  ///< d' S^-1 d
  double gate = 0.0;            ///< the threshold used (0 = no gate)
  MeasurementVector innovation;
};

struct EkfOptions {
  double min_variance = 1e-12;            ///< R's diagonal is floored here
  double max_position_variance_m2 = 1e8;  ///< beyond this (10 km 1-sigma) the filter has diverged
};

class Ekf {
 public:
  explicit Ekf(EkfOptions options = {}) : opt_(options) {}

  void reset(const StateLayout& layout, const StateVector& x0, const StateMatrix& P0);
  bool initialised() const { return initialised_; }
  void clear() { initialised_ = false; }

  const StateLayout& layout() const { return layout_; }
  const StateVector& x() const { return x_; }
  const StateMatrix& P() const { return P_; }

  /// Sets x to the predicted state and P = F P F' + Q. Returns false (state unchanged) if the
  /// result is not finite.
  bool predict(const StateVector& x_pred, const StateMatrix& F, const StateMatrix& Q);

  /// Measurement update with z, R. gate_chi2 <= 0 disables the gate.
  UpdateResult update(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R,
                      double gate_chi2);

  /// Measurement update that holds the state at `held` (a Schmidt "consider" update): that state's
  /// gain is zero, so neither it nor its variance changes, while its uncertainty enters the
  /// innovation covariance and its covariances with the updated states follow (Joseph form).
  /// With held outside the state, the same as update().
  UpdateResult update_holding(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R,
                              double gate_chi2, int held);

  /// Innovation and its covariance without updating.
  void innovation(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R,
                  MeasurementVector& d, MeasurementMatrix& S) const;

  /// Applies a physical bound (StateBound::apply, e.g. a pedestrian's radial acceleration).
  /// Returns true if the state was outside.
  bool constrain(const StateBound& bound);

  /// Adds to the covariance (e.g. a position re-initialisation after a gap). Keeps P symmetric.
  void inflate(int index, double add_variance);

  /// Finite state, symmetric positive diagonal, position variance below the divergence bound.
  bool healthy() const;

 private:
  friend class SessionStateCodec;  ///< engine/session_state.cpp reads and restores every member
  bool check(const StateVector& x, const StateMatrix& P) const;
  /// An update's common start: R symmetrised and floored, H and the innovation d (angles wrapped);
  /// false for inputs of the wrong size or not finite.
  bool prepare_update(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R_in,
                      MeasurementMatrix& R, MeasurementJacobian& H, MeasurementVector& d, UpdateResult& res) const;
  /// An update's common end: the candidate x, P taken if healthy.
  UpdateResult commit_update(StateVector& x, StateMatrix& P, UpdateResult res);

  EkfOptions opt_;
  StateLayout layout_;
  StateVector x_;
  StateMatrix P_;
  bool initialised_ = false;
  bool covariance_checked_ = false;  ///< P_ passed check() in an update and has not changed since
};

}  // namespace wikaf::engine
