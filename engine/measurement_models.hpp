#pragma once
// Measurement models as small classes: h(x), its Jacobian H, and which components are angles.
// R is chosen per reading by the prefilter and passed to Ekf::update alongside.
#include <initializer_list>

#include <Eigen/Core>

#include "engine/state.hpp"

namespace wikaf::engine {

inline constexpr int kMaxMeasurementDim = 3;
using MeasurementVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxMeasurementDim, 1>;
using MeasurementMatrix =
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxMeasurementDim, kMaxMeasurementDim>;
using MeasurementJacobian = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxMeasurementDim, kMaxStates>;

/// z from its components, e.g. measurement_vector({y_east_m, x_north_m}).
inline MeasurementVector measurement_vector(std::initializer_list<double> values) {
  MeasurementVector z(static_cast<int>(values.size()));
  int i = 0;
  for (double v : values) z(i++) = v;
  return z;
}

/// A diagonal R from its variances (units squared of z's components).
inline MeasurementMatrix diagonal_noise(std::initializer_list<double> variances) {
  const int m = static_cast<int>(variances.size());
  MeasurementMatrix R = MeasurementMatrix::Zero(m, m);
  int i = 0;
  for (double v : variances) R(i, i) = v, ++i;
  return R;
}

class MeasurementModel {
 public:
  virtual ~MeasurementModel() = default;
  virtual int dim() const = 0;
  virtual MeasurementVector h(const StateVector& x) const = 0;
  virtual MeasurementJacobian jacobian(const StateVector& x) const = 0;
  /// True for components that are angles (innovations wrapped to (-pi, pi]).
  virtual bool is_angle(int /*component*/) const { return false; }
  virtual const char* name() const = 0;
};

/// GNSS position of receiver r: z = [Y + b_e(r), X + b_n(r)].
class GnssPositionMeasurement final : public MeasurementModel {
 public:
  GnssPositionMeasurement(const StateLayout& s, int receiver) : s_(s), r_(receiver) {}
  int dim() const override { return 2; }
  MeasurementVector h(const StateVector& x) const override;
  MeasurementJacobian jacobian(const StateVector& x) const override;
  const char* name() const override { return "gnss_position"; }

 private:
  StateLayout s_;
  int r_;
};

/// Compass c: z = alpha + offset(c) (the reading of a compass mounted with a fixed offset); for a
/// sluggish compass with a low-pass state, z = lp(c) + offset(c).
class CompassMeasurement final : public MeasurementModel {
 public:
  CompassMeasurement(const StateLayout& s, int compass) : s_(s), c_(compass) {}
  int dim() const override { return 1; }
  MeasurementVector h(const StateVector& x) const override;
  MeasurementJacobian jacobian(const StateVector& x) const override;
  bool is_angle(int) const override { return true; }
  const char* name() const override { return "compass"; }

 private:
  StateLayout s_;
  int c_;
};

/// Step-derived speed: nominal step length x step-count difference / dt = v_t, the step speed
/// (the walked speed is scale x v_t).
class StepSpeedMeasurement final : public MeasurementModel {
 public:
  explicit StepSpeedMeasurement(const StateLayout& s) : s_(s) {}
  int dim() const override { return 1; }
  MeasurementVector h(const StateVector& x) const override;
  MeasurementJacobian jacobian(const StateVector& x) const override;
  const char* name() const override { return "step_speed"; }

 private:
  StateLayout s_;
};

/// The walked speed itself, scale x v_t (v_t without a scale state): on stairs, where a step's
/// horizontal length is the stair's going, not the walker's step length times the scale (the
/// steps updater holds the scale in this update: Ekf::update_holding).
class WalkedSpeedMeasurement final : public MeasurementModel {
 public:
  explicit WalkedSpeedMeasurement(const StateLayout& s) : s_(s) {}
  int dim() const override { return 1; }
  MeasurementVector h(const StateVector& x) const override;
  MeasurementJacobian jacobian(const StateVector& x) const override;
  const char* name() const override { return "walked_speed"; }

 private:
  StateLayout s_;
};

/// Standing still (no steps): v = 0 and, in model (a), a_r = 0.
class StandstillMeasurement final : public MeasurementModel {
 public:
  explicit StandstillMeasurement(const StateLayout& s) : s_(s) {}
  int dim() const override { return s_.ar >= 0 ? 2 : 1; }
  MeasurementVector h(const StateVector& x) const override;
  MeasurementJacobian jacobian(const StateVector& x) const override;
  const char* name() const override { return "standstill"; }

 private:
  StateLayout s_;
};

/// Known point: z = [Y, X] (the true position, no receiver error).
class AnchorMeasurement final : public MeasurementModel {
 public:
  explicit AnchorMeasurement(const StateLayout& s) : s_(s) {}
  int dim() const override { return 2; }
  MeasurementVector h(const StateVector& x) const override;
  MeasurementJacobian jacobian(const StateVector& x) const override;
  const char* name() const override { return "anchor"; }

 private:
  StateLayout s_;
};

}  // namespace wikaf::engine
