#include "engine/state.hpp"

namespace wikaf::engine {

const char* to_string(MotionModelKind k) {
  return k == MotionModelKind::circular ? "circular" : "causal";
}

StateLayout StateLayout::for_model(MotionModelKind kind) {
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
  s.size = next;
  return s;
}

}  // namespace wikaf::engine
