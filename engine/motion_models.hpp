#pragma once
// The paper's two pedestrian motion models (spec section 4) as process models: f(x,u), its
// Jacobian F and the process noise Q(dt). Both act on the kinematic states and leave the augmented
// states to augmented_transition() (shared by both models).
#include <array>

#include "engine/state.hpp"

namespace wikaf::engine {

struct MotionNoiseOptions {
  double tangential_accel_sigma_mps2 = 0.35;  ///< white tangential acceleration
  double radial_jerk_sigma_mps3 = 0.8;        ///< model (a): white radial jerk
  double heading_rate_sigma_rad_s = 0.01;     ///< model (b): unmodelled heading change
  double standstill_speed_mps = 0.2;          ///< model (a): v0 in the turn rate a_r v/(v^2+v0^2)
  double radial_accel_max_mps2 = 3.0;         ///< model (a): |a_r| bound of a walking person
  double speed_max_mps = 8.0;                 ///< bound on |v_t| of a person on foot
};

/// Model (a), Wang's kinematic uniform circular motion:
///   Y+ = Y + v sin(a) dt + a_r cos(a) dt^2/2,  X+ = X + v cos(a) dt - a_r sin(a) dt^2/2,
///   alpha+ = alpha + omega dt,  v+ = v,  a_r+ = a_r.
/// The turn rate a_r / v is singular at standstill; it is regularised as
/// omega = a_r v / (v^2 + v0^2), which equals a_r / v for v >> v0 and goes to 0 with v.
class CircularMotionModel {
 public:
  CircularMotionModel(const StateLayout& layout, const MotionNoiseOptions& noise) : s_(layout), n_(noise) {}
  StateVector f(const StateVector& x, double dt_s) const;
  StateMatrix jacobian(const StateVector& x, double dt_s) const;
  StateMatrix process_noise(const StateVector& x, double dt_s) const;
  double turn_rate_rad_s(double v_mps, double ar_mps2) const;

 private:
  StateLayout s_;
  MotionNoiseOptions n_;
};

/// Model (b), Eichhorn's causally modified circular motion, control u = compass turn (rad):
///   Y+ = Y + L sin(psi), X+ = X + L cos(psi), alpha+ = alpha + u, v+ = v,
///   L = v dt sinc(u/2), psi = alpha + u/2  (equal to the paper's form, safe at u = 0).
class CausalMotionModel {
 public:
  CausalMotionModel(const StateLayout& layout, const MotionNoiseOptions& noise) : s_(layout), n_(noise) {}
  StateVector f(const StateVector& x, double dt_s, double u_rad) const;
  StateMatrix jacobian(const StateVector& x, double dt_s, double u_rad) const;
  StateVector control_jacobian(const StateVector& x, double dt_s, double u_rad) const;  ///< G_u
  /// Q = G_t q_t G_t' + G_u sigma_u^2 G_u' + heading noise.
  StateMatrix process_noise(const StateVector& x, double dt_s, double u_rad, double u_sigma_rad) const;

 private:
  StateLayout s_;
  MotionNoiseOptions n_;
};

/// The low-pass output of each sluggish compass follows the predicted heading:
///   lp+ = lp + g wrap(alpha+ - lp),  g = 1 - exp(-dt / lag_s),
/// applied to x (already holding alpha+), F and Q after the kinematic model (alpha+'s row and its
/// process noise carry over to lp+ with the factor g).
void lowpass_transition(const StateLayout& s, const std::array<double, 2>& lag_s, double dt_s, StateVector& x,
                        StateMatrix& F, StateMatrix& Q);

/// Noise of the augmented states for one prediction step.
struct AugmentedNoise {
  std::array<double, 2> gnss_bias_sigma_m{2.0, 5.0};  ///< stationary 1-sigma per axis, per receiver
  std::array<double, 2> gnss_bias_tau_s{40.0, 20.0};  ///< correlation time per receiver
  /// The stationary sigma of the previous step: when it grew (the receiver's class got worse),
  /// the error variance is raised by the difference.
  std::array<double, 2> previous_gnss_bias_sigma_m{2.0, 5.0};
  double offset_drift_rad2_per_s = 1e-7;  ///< random walk of the compass offsets
  double scale_drift_per_s = 1e-5;        ///< random walk (variance per s) of the step scale
};

/// Applies the Gauss-Markov GNSS errors and the random walks of offsets and scale to x, F and Q.
/// When a receiver's stationary sigma grew since the previous step (its class got worse), the
/// error variance is raised by the difference, so that P never claims more than it can give.
void augmented_transition(const StateLayout& s, const AugmentedNoise& noise, double dt_s, StateVector& x,
                          StateMatrix& F, StateMatrix& Q);

/// The filter's speed state is the step speed v_t (what the step counter measures); the motion
/// models move the position with the walked speed scale * v_t. to_walked_speed(x) is x with v_t
/// replaced by the walked speed: the models run on it. from_walked_speed then maps their
/// prediction (x_pred, F, Q, all in walked speed, from the filter's x) back to the step speed at
/// the predicted scale: x_pred = T^-1(f(T(x))), F = J_T^-1 F J_T(x), Q = J_T^-1 Q J_T^-1'.
/// scale_coupled false (no step count to measure v_t in this epoch): the scale is held as a
/// constant in the mapping, so that what only the product shows (GNSS without steps) does not
/// move the scale along the direction no measurement sees.
StateVector to_walked_speed(const StateLayout& s, const StateVector& x);
void from_walked_speed(const StateLayout& s, const StateVector& x, StateVector& x_pred, StateMatrix& F, StateMatrix& Q,
                       bool scale_coupled = true);

}  // namespace wikaf::engine
