#pragma once
// The filter state: named indices (never bare numbers), fixed maximum size (no heap).
// Kinematic part per motion model, then the augmented states shared by both models:
//   model (a) circular:  [Y, X, alpha, v_t, a_r | b_e0, b_n0, b_e1, b_n1 | off_0, off_1 | scale]
//   model (b) causal:    [Y, X, alpha, v_t      | b_e0, b_n0, b_e1, b_n1 | off_0, off_1 | scale]
//   then, per compass with a low-pass (a sluggish instrument such as the DRM III): [lp_c]
//   then, when modelled, the magnetic disturbance both compasses see: [d]
//   then, in model (b) with a gyroscope as the control input and its bias estimated: [b_g]
// Y east, X north (m); alpha heading of travel, rad from north clockwise; v_t the step speed
// (m/s): the walked speed divided by the step-length scale, i.e. the speed the step counter
// measures with the nominal step length, so that steps measure a state directly (the walked
// speed scale * v_t is what moves the position; walked_speed_mps); a_r radial acceleration (m/s^2, positive = turning clockwise); b_* the time-correlated
// GNSS error of receiver 0/1 (m); off_* the compass mounting offsets (rad); scale the step-length
// scale factor (true step length / nominal); lp_c the output of compass c's low-pass filter
// (the heading it currently shows, before its mounting offset), rad; d the external magnetic
// disturbance (cars, lamp posts, street cabinets; a building's steel), a first-order
// Gauss-Markov angle, in time or in distance walked, added to the heading both compasses
// measure, rad; b_g the rate bias of the gyroscope whose turns are the
// control input (rad/s, the turn measured over dt is the walked turn plus b_g dt).
#include <Eigen/Core>
#include <array>

namespace wikaf::engine {

inline constexpr int kMaxStates = 15;  ///< the largest layout: either model with every optional state
using StateVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxStates, 1>;
using StateMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxStates, kMaxStates>;

/// F P F' for a transition matrix that is mostly identity: computed by F's nonzero pattern
/// (a few kinematic rows are dense, the rest diagonal), about a sixth of the dense cost.
StateMatrix sandwich_product(const StateMatrix& F, const StateMatrix& P);

/// A physical bound on one state (a person on foot), applied by the filter and the smoother.
struct StateBound {
  int index = -1;
  double low = 0.0, high = 0.0;
  /// >= 0: the bound holds for x(index) * x(times_index) (the walked speed: step speed x scale),
  /// so x(index) is held to [low, high] / x(times_index). Bounds are applied in their order.
  int times_index = -1;
  /// Clamps x(index); returns true if it was outside.
  bool apply(StateVector& x) const;
};

enum class MotionModelKind {
  circular,  ///< model (a): Wang's kinematic uniform circular motion, 5 kinematic states
  causal,    ///< model (b): Eichhorn's causally modified circular motion, compass turn as control
};
const char* to_string(MotionModelKind k);

struct StateLayout {
  int y = 0, x = 1, alpha = 2, v = 3;
  int ar = -1;                ///< radial acceleration, model (a) only
  int bias_e[2] = {-1, -1};   ///< GNSS error east per receiver
  int bias_n[2] = {-1, -1};   ///< GNSS error north per receiver
  int offset[2] = {-1, -1};   ///< compass mounting offset per compass
  int scale = -1;             ///< step-length scale
  int lowpass[2] = {-1, -1};  ///< low-pass output per sluggish compass
  int disturbance = -1;       ///< magnetic disturbance seen by both compasses, rad
  int rate_bias = -1;         ///< model (b): rate bias of a gyroscope control turn, rad/s
  int size = 0;
  int kinematic_size = 0;

  /// compass_lowpass[c]: give compass c a low-pass state (its lag is modelled, not ignored).
  /// magnetic_disturbance: a state for the external field disturbance both compasses see.
  /// control_rate_bias: model (b) only, a state for the rate bias of a gyroscope control input.
  static StateLayout for_model(MotionModelKind kind, std::array<bool, 2> compass_lowpass = {false, false},
                               bool magnetic_disturbance = false, bool control_rate_bias = false);
  bool is_angle(int index) const { return index == alpha || index == lowpass[0] || index == lowpass[1]; }
  /// Wraps every angle state to (-pi, pi].
  void wrap_angles(StateVector& x) const;
};

/// The walked speed scale * v_t (m/s) and its 1-sigma (first order), the speed the motion models
/// move the position with. Without a step-length scale state it is v_t.
/// The walked speed scale x step speed, and its sigma (every for_model layout has the scale).
double walked_speed_mps(const StateVector& x, const StateLayout& s);
double walked_speed_sigma_mps(const StateVector& x, const StateMatrix& P, const StateLayout& s);

}  // namespace wikaf::engine
