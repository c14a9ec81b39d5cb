#pragma once
// Rauch-Tung-Striebel smoother over a stored walk (Session history with keep_history = true).
// Segments (between filter re-initialisations) are smoothed independently.
#include <vector>

#include "engine/session.hpp"

namespace wikaf::engine {

struct SmoothedState {
  double t_s = 0.0;
  StateVector x;
  StateMatrix P;
};

/// One smoothed state per history step, in the same order.
/// `bounds` (Session::state_bounds()) are applied to each smoothed state, as the filter does.
std::vector<SmoothedState> rts_smooth(const std::vector<FilterStep>& history, const StateLayout& layout,
                                      const std::vector<StateBound>& bounds = {});

/// The same backward pass written in Eigen expressions, for any number of states: the reference
/// that rts_smooth's fixed-size passes (11 to 14 states) reproduce bit for bit. For tests.
std::vector<SmoothedState> rts_smooth_reference(const std::vector<FilterStep>& history, const StateLayout& layout,
                                                const std::vector<StateBound>& bounds = {});

}  // namespace wikaf::engine
