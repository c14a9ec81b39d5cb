#pragma once
// The ideal causal filter for a simulated walk: the position estimate of a filter that knew
// everything the simulator knows except what no sensor of the walk tells it. It is a linear
// Kalman filter with
// - the simulator's GNSS error model exactly (per class and receiver: the Gauss-Markov part with
//   its sigma and correlation time, the white part), fed the fixes the simulator delivered, the
//   injected jumps left out (an oracle);
// - the walked path exactly, but for a step-length scale error and a heading error that are
//   constant over the walk and have the session's a priori sigmas (the step counter does not know
//   the walker's step length, nor a compass its mounting: only the fixes tell them). By default
//   the path it is given is the true one (the a priori guesses exactly right, the best case).
// For that linear-Gaussian model it is the minimum mean-square-error causal estimate: over many
// walks no filter that has to allow for the two unknowns does better. On a few seeds another
// filter can come out below it by chance (its error is a sample too). The live filter also has
// compass and step noise, magnetic disturbances and turns to estimate, so where the fixes decide
// the position the ideal filter shows how much of the error is the receivers' own, and in gaps
// (where it knows the path) how much dead reckoning adds. Pure computation (`wikaf eval` prints it
// per report section).
#include <vector>

#include "engine/simulator.hpp"

namespace wikaf::engine {

struct IdealFilterOptions {
  double scale_sigma = 0.10;        ///< a priori 1-sigma of the step-length scale factor
  double heading_sigma_rad = 0.0;   ///< a priori 1-sigma of the heading (the mounting offsets)
  /// The errors of the path the estimator is given: its steps are (1 + scale_error) times the
  /// true ones, turned by heading_error_rad (clockwise). 0: the true path.
  double scale_error = 0.0;
  double heading_error_rad = 0.0;
};

/// Horizontal error of the ideal filter's estimate at each epoch of the walk, m (NaN before its first fix).
std::vector<double> ideal_filter_errors_m(const Scenario& scenario, const std::vector<SimEpoch>& walk,
                                          const IdealFilterOptions& options);

}  // namespace wikaf::engine
