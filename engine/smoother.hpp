#pragma once
// Rauch-Tung-Striebel smoother over a stored walk (Session history with keep_history = true).
// Segments (between filter re-initialisations) are smoothed independently.
#include <cstddef>
#include <functional>
#include <span>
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

/// The session's estimates with the smoothed state of its history (a session that kept it,
/// SessionOptions::keep_history): each valid estimate whose time a history step has takes that
/// step's smoothed position (local and geographic), covariance, 1-sigma radius, heading and walked
/// speed with their sigmas; the others, and every other member, stay as they were. `smoothed[i]`
/// says whether estimate i took a smoothed state. live is what session.process() returned, in order.
struct SmoothedTrack {
  std::vector<Estimate> estimates;
  std::vector<bool> smoothed;
};
SmoothedTrack smoothed_estimates(const Session& session, std::vector<Estimate> live);

/// The same in place: `estimates` (what session.process() returned, in order) take their smoothed
/// states; returns `smoothed`. progress(first, estimates), when given, is called during the
/// backward pass each time more estimates are final, last with first = 0: estimates[first..] are
/// written and the pass touches them no more (a caller may encode them meanwhile, in a thread of
/// its own, which it stops before the vector goes, also when this throws).
using SmoothingProgress = std::function<void(std::size_t first, std::span<Estimate> estimates)>;
std::vector<bool> smooth_in_place(const Session& session, std::vector<Estimate>& estimates,
                                  const SmoothingProgress& progress = {});

/// The same backward pass written in Eigen expressions, for any number of states: the reference
/// that rts_smooth's fixed-size passes (11 to 14 states) reproduce bit for bit. For tests.
std::vector<SmoothedState> rts_smooth_reference(const std::vector<FilterStep>& history, const StateLayout& layout,
                                                const std::vector<StateBound>& bounds = {});

}  // namespace wikaf::engine
