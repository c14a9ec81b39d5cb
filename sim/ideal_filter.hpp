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
// For that linear-Gaussian model it is the causal estimate of least expected error over walks
// whose scale and heading errors follow those priors. `wikaf eval` runs it on the true path (the
// errors at their prior mean, close to the simulated walker's own): there a filter with tighter
// priors would beat it, so what it shows is what a filter reaches that has to allow for a
// realistic step-length and mounting uncertainty. Its position offset has no process noise: it
// averages the fixes over the whole walk through the path, so after the first section its figures
// say what exact knowledge of the path would give, not what the receivers alone allow. Pure
// computation.
#include <cmath>
#include <vector>

#include "sim/simulator.hpp"

namespace wikaf::engine {

struct IdealFilterOptions {
  double scale_sigma = 0.10;       ///< a priori 1-sigma of the step-length scale factor
  double heading_sigma_rad = 0.0;  ///< a priori 1-sigma of the heading (the mounting offsets)
  /// The errors of the path the estimator is given: its steps are (1 + scale_error) times the
  /// true ones, turned by heading_error_rad (clockwise). 0: the true path.
  double scale_error = 0.0;
  double heading_error_rad = 0.0;
};

/// The ideal filter's estimate at one epoch: its error against the truth and its covariance.
struct IdealFilterEpoch {
  double error_east_m = NAN, error_north_m = NAN;  ///< NaN before its first fix
  double cov_ee_m2 = NAN, cov_en_m2 = NAN, cov_nn_m2 = NAN;
  double error_m() const { return std::hypot(error_east_m, error_north_m); }
};

/// The ideal filter run over the walk, one entry per epoch.
std::vector<IdealFilterEpoch> run_ideal_filter(const Scenario& scenario, const std::vector<SimEpoch>& walk,
                                               const IdealFilterOptions& options);

}  // namespace wikaf::engine
