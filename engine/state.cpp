#include "engine/state.hpp"

#include "engine/units.hpp"

namespace wikaf::engine {

void StateLayout::wrap_angles(StateVector& x) const {
  x(alpha) = wrap_angle_rad(x(alpha));
  for (int c = 0; c < 2; ++c)
    if (lowpass[c] >= 0) x(lowpass[c]) = wrap_angle_rad(x(lowpass[c]));
}

const char* to_string(MotionModelKind k) {
  return k == MotionModelKind::circular ? "circular" : "causal";
}

StateLayout StateLayout::for_model(MotionModelKind kind, std::array<bool, 2> compass_lowpass) {
  StateLayout s;
  int next = 4;
  if (kind == MotionModelKind::circular) s.ar = next++;
  s.kinematic_size = next;
  for (int r = 0; r < 2; ++r) {
    s.bias_e[r] = next++;
    s.bias_n[r] = next++;
  }
  for (int c = 0; c < 2; ++c) s.offset[c] = next++;
  s.scale = next++;
  for (int c = 0; c < 2; ++c)
    if (compass_lowpass[c]) s.lowpass[c] = next++;
  s.size = next;
  return s;
}

}  // namespace wikaf::engine
