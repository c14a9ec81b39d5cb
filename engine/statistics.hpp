#pragma once
// Distribution functions for the engine's statistical tests: the regularized incomplete beta and
// gamma functions, and from them Student-t and chi-square distribution functions and quantiles,
// plus the standard normal. Implemented here (no Boost) so the engine needs only the standard
// library. Invalid arguments (dof <= 0, probabilities outside (0, 1), NaN) return NaN; nothing
// throws. All functions are pure and thread-safe (no std::lgamma, which may write signgam).
namespace wikaf::engine {

/// ln Gamma(x) for x > 0 (Lanczos approximation, relative error below 1e-14). NaN for x <= 0.
double log_gamma(double x);

/// Regularized incomplete beta function I_x(a, b), a > 0, b > 0, 0 <= x <= 1 (continued fraction,
/// modified Lentz; Numerical Recipes 6.4). Accurate to about 1e-13.
double regularized_incomplete_beta(double a, double b, double x);

/// Regularized lower incomplete gamma function P(a, x) = gamma(a, x) / Gamma(a), a > 0, x >= 0
/// (series for x < a + 1, continued fraction otherwise).
double regularized_gamma_p(double a, double x);

/// Standard normal distribution function Phi(z).
double normal_cdf(double z);
/// Standard normal quantile: z with Phi(z) = p, 0 < p < 1.
double normal_quantile(double p);

/// Student-t distribution function with dof > 0 degrees of freedom (dof may be non-integer).
double student_t_cdf(double t, double dof);
/// Student-t quantile: t with F(t) = p, 0 < p < 1. E.g. student_t_quantile(0.975, 10) = 2.228.
double student_t_quantile(double p, double dof);
/// Two-sided critical value of the t-test at significance level alpha (e.g. 0.05):
/// student_t_quantile(1 - alpha / 2, dof).
double student_t_critical_two_sided(double alpha, double dof);

/// Chi-square distribution function with dof > 0 degrees of freedom.
double chi_square_cdf(double x, double dof);
/// Chi-square quantile: x with F(x) = p, 0 < p < 1. E.g. chi_square_quantile(0.95, 2) = 5.991.
double chi_square_quantile(double p, double dof);

}  // namespace wikaf::engine
