#include "engine/measurement_models.hpp"

#include "engine/units.hpp"

namespace wikaf::engine {

namespace {
MeasurementJacobian zero_jacobian(int m, int n) { return MeasurementJacobian::Zero(m, n); }
}  // namespace

MeasurementVector GnssPositionMeasurement::h(const StateVector& x) const {
  MeasurementVector z(2);
  z << x(s_.y) + x(s_.bias_e[r_]), x(s_.x) + x(s_.bias_n[r_]);
  return z;
}
MeasurementJacobian GnssPositionMeasurement::jacobian(const StateVector&) const {
  MeasurementJacobian H = zero_jacobian(2, s_.size);
  H(0, s_.y) = 1.0;
  H(0, s_.bias_e[r_]) = 1.0;
  H(1, s_.x) = 1.0;
  H(1, s_.bias_n[r_]) = 1.0;
  return H;
}

MeasurementVector CompassMeasurement::h(const StateVector& x) const {
  MeasurementVector z(1);
  // A sluggish compass shows its low-pass state (which holds the disturbance); a fast one the
  // heading plus the disturbance.
  const bool lp = s_.lowpass[c_] >= 0;
  const double d = !lp && s_.disturbance >= 0 ? x(s_.disturbance) : 0.0;
  z << wrap_angle_rad(x(lp ? s_.lowpass[c_] : s_.alpha) + d + x(s_.offset[c_]));
  return z;
}
MeasurementJacobian CompassMeasurement::jacobian(const StateVector&) const {
  MeasurementJacobian H = zero_jacobian(1, s_.size);
  const bool lp = s_.lowpass[c_] >= 0;
  H(0, lp ? s_.lowpass[c_] : s_.alpha) = 1.0;
  if (!lp && s_.disturbance >= 0) H(0, s_.disturbance) = 1.0;
  H(0, s_.offset[c_]) = 1.0;
  return H;
}

MeasurementVector StepSpeedMeasurement::h(const StateVector& x) const {
  MeasurementVector z(1);
  z << x(s_.v);
  return z;
}
MeasurementJacobian StepSpeedMeasurement::jacobian(const StateVector&) const {
  MeasurementJacobian H = zero_jacobian(1, s_.size);
  H(0, s_.v) = 1.0;
  return H;
}

MeasurementVector WalkedSpeedMeasurement::h(const StateVector& x) const {
  MeasurementVector z(1);
  z << (s_.scale >= 0 ? x(s_.scale) * x(s_.v) : x(s_.v));
  return z;
}
MeasurementJacobian WalkedSpeedMeasurement::jacobian(const StateVector& x) const {
  MeasurementJacobian H = zero_jacobian(1, s_.size);
  H(0, s_.v) = s_.scale >= 0 ? x(s_.scale) : 1.0;
  if (s_.scale >= 0) H(0, s_.scale) = x(s_.v);
  return H;
}

MeasurementVector StandstillMeasurement::h(const StateVector& x) const {
  MeasurementVector z(dim());
  z(0) = x(s_.v);
  if (s_.ar >= 0) z(1) = x(s_.ar);
  return z;
}
MeasurementJacobian StandstillMeasurement::jacobian(const StateVector&) const {
  MeasurementJacobian H = zero_jacobian(dim(), s_.size);
  H(0, s_.v) = 1.0;
  if (s_.ar >= 0) H(1, s_.ar) = 1.0;
  return H;
}

MeasurementVector AnchorMeasurement::h(const StateVector& x) const {
  MeasurementVector z(2);
  z << x(s_.y), x(s_.x);
  return z;
}
MeasurementJacobian AnchorMeasurement::jacobian(const StateVector&) const {
  MeasurementJacobian H = zero_jacobian(2, s_.size);
  H(0, s_.y) = 1.0;
  H(1, s_.x) = 1.0;
  return H;
}

}  // namespace wikaf::engine
