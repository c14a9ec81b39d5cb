#include "engine/session.hpp"

#include "engine/prefilter_record.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#include "engine/update_anchor.hpp"
#include "engine/update_compass.hpp"
#include "engine/update_floor.hpp"
#include "engine/update_steps.hpp"

namespace wikaf::engine {

namespace {

const CompassReading* find_compass(const Epoch& e, int slot) {
  for (const CompassReading& c : e.compass)
    if (c.sensor == slot) return &c;
  return nullptr;
}

bool finite_or_absent(const std::optional<double>& v) { return !v || std::isfinite(*v); }

/// A fix this far from every reference, m, is looked at for a unit error...
constexpr double kUnitsHintFarM = 1000e3;
/// ...and hinted at when, its values read as radians, it lies this near a reference, m.
constexpr double kUnitsHintNearM = 50e3;

/// Great-circle distance on a sphere of the Earth's mean radius, m (a unit hint needs no ellipsoid).
double great_circle_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg) {
  constexpr double kEarthMeanRadiusM = 6371008.8;
  const double p1 = deg_to_rad(lat1_deg), p2 = deg_to_rad(lat2_deg);
  const double dp = p2 - p1, dl = deg_to_rad(lon2_deg - lon1_deg);
  const double a =
      std::sin(dp / 2) * std::sin(dp / 2) + std::cos(p1) * std::cos(p2) * std::sin(dl / 2) * std::sin(dl / 2);
  return 2.0 * kEarthMeanRadiusM * std::asin(std::min(1.0, std::sqrt(a)));
}

/// Adds the hint GNSS_UNITS_RADIANS (flag and reason) for each fix far from every reference (the
/// frame's origin: the configured origin, the first anchor or the first fix; this epoch's anchor;
/// the receiver's previous fix) that read as radians would lie near one: degrees expected.
void hint_wrong_units(const std::optional<LocalFrame>& frame, const SessionKnowledge& know, const Epoch& epoch,
                      Estimate& est) {
  if (!frame) return;
  for (const GnssFix& g : epoch.gnss) {
    if (g.receiver < 0 || g.receiver >= kSensorSlots) continue;
    // Read as radians: an ordinary fix in degrees (beyond 1.57 and 3.14 of them) has no such reading.
    const double lat_as_rad_deg = rad_to_deg(g.lat_deg), lon_as_rad_deg = rad_to_deg(g.lon_deg);
    if (std::abs(lat_as_rad_deg) > 90.0 || std::abs(lon_as_rad_deg) > 180.0) continue;
    struct Reference {
      GeoPoint at;
      const char* name;
    };
    std::array<Reference, 3> refs{};
    std::size_t n = 0;
    refs[n++] = {frame->origin(), "the session's origin"};
    if (epoch.anchor) refs[n++] = {GeoPoint{epoch.anchor->lat_deg, epoch.anchor->lon_deg, 0.0}, "the anchor"};
    if (const SessionKnowledge::Fix& last = know.last_fix[g.receiver]; last.valid)
      refs[n++] = {frame->to_geo(last.y_east_m, last.x_north_m), "the previous fix"};
    for (std::size_t k = 0; k < n; ++k) {
      const Reference& ref = refs[k];
      const double far_m = great_circle_m(ref.at.lat_deg, ref.at.lon_deg, g.lat_deg, g.lon_deg);
      const double near_m = great_circle_m(ref.at.lat_deg, ref.at.lon_deg, lat_as_rad_deg, lon_as_rad_deg);
      if (far_m < kUnitsHintFarM || near_m > kUnitsHintNearM) continue;
      char text[256];
      std::snprintf(text, sizeof text,
                    "the fix lies %.0f km from %s, but read as radians (%.4f, %.4f deg) it would lie %.3g km from "
                    "it: lat_deg and lon_deg are in degrees",
                    far_m / 1e3, ref.name, lat_as_rad_deg, lon_as_rad_deg, near_m / 1e3);
      add_flag(est, "GNSS_UNITS_RADIANS");
      est.reasons.push_back({"GNSS_UNITS_RADIANS", "session.units_hint", slot_name("gnss", g.receiver), text});
      break;
    }
  }
}

/// A copy of the epoch without the readings that carry a non-finite value (and without the
/// optional values that are not finite). Returns false if there was nothing to leave out.
bool drop_non_finite(const Epoch& in, Epoch& out) {
  bool bad = false;
  for (const CompassReading& c : in.compass) bad |= !std::isfinite(c.azimuth_rad) || !finite_or_absent(c.field_ut);
  for (const PressureReading& p : in.pressure)
    bad |= !std::isfinite(p.pressure_hpa) || !finite_or_absent(p.temperature_c);
  for (const GnssFix& g : in.gnss)
    bad |= !std::isfinite(g.lat_deg) || !std::isfinite(g.lon_deg) || !finite_or_absent(g.height_m) ||
           !finite_or_absent(g.accuracy_m) || !finite_or_absent(g.hdop) || !finite_or_absent(g.speed_mps) ||
           !finite_or_absent(g.course_rad);
  if (in.steps) bad |= !finite_or_absent(in.steps->step_length_m);
  if (in.anchor)
    bad |=
        !std::isfinite(in.anchor->lat_deg) || !std::isfinite(in.anchor->lon_deg) || !std::isfinite(in.anchor->sigma_m);
  if (!bad) return false;
  out = in;
  const auto clear = [](std::optional<double>& v) {
    if (v && !std::isfinite(*v)) v.reset();
  };
  std::erase_if(out.compass, [](const CompassReading& c) { return !std::isfinite(c.azimuth_rad); });
  for (CompassReading& c : out.compass) clear(c.field_ut);
  std::erase_if(out.pressure, [](const PressureReading& p) { return !std::isfinite(p.pressure_hpa); });
  for (PressureReading& p : out.pressure) clear(p.temperature_c);
  std::erase_if(out.gnss, [](const GnssFix& g) { return !std::isfinite(g.lat_deg) || !std::isfinite(g.lon_deg); });
  for (GnssFix& g : out.gnss)
    clear(g.height_m), clear(g.accuracy_m), clear(g.hdop), clear(g.speed_mps), clear(g.course_rad);
  if (out.steps) clear(out.steps->step_length_m);
  if (out.anchor &&
      !(std::isfinite(out.anchor->lat_deg) && std::isfinite(out.anchor->lon_deg) && std::isfinite(out.anchor->sigma_m)))
    out.anchor.reset();
  return true;
}

}  // namespace

Session::Session(SessionOptions options, const Prefilter& prefilter)
    : opt_(std::move(options)),
      prefilter_(&prefilter),
      layout_(StateLayout::for_model(opt_.motion_model,
                                     {opt_.stochastic.compass[0].lag_s > 0 && opt_.model_compass_lag,
                                      opt_.stochastic.compass[1].lag_s > 0 && opt_.model_compass_lag},
                                     opt_.model_magnetic_disturbance && opt_.stochastic.magnetic.modelled(),
                                     opt_.stochastic.compass[opt_.control_compass].gyroscope &&
                                         opt_.stochastic.compass[opt_.control_compass].rate_bias_sigma_radps > 0)),
      ekf_(opt_.ekf),
      gnss_(opt_.gap_escape_rejections),
      floor_tracker_(opt_.floor) {
  if (opt_.origin) frame_.emplace(opt_.origin->lat_deg, opt_.origin->lon_deg, opt_.origin->height_m);
  for (int r = 0; r < kSensorSlots; ++r) {
    const GnssReceiverProfile& p = opt_.stochastic.gnss[r];
    const double total = p.default_accuracy_m / std::sqrt(2.0);
    aug_noise_.gnss_bias_sigma_m[r] = std::sqrt(std::max(total * total - p.white_sigma_m * p.white_sigma_m, 0.01));
    aug_noise_.gnss_bias_tau_s[r] = p.bias_tau_s;
  }
  aug_noise_.previous_gnss_bias_sigma_m = aug_noise_.gnss_bias_sigma_m;
  if (!opt_.estimate_step_scale) aug_noise_.scale_drift_per_s = 0.0;
  const MotionNoiseOptions& mn = opt_.motion_noise;
  // The speed bound is on the walked speed (scale x step speed), so the scale is bounded first.
  bounds_ = {{layout_.scale, 0.5, 2.0}, {layout_.v, -0.5, mn.speed_max_mps, layout_.scale}};
  if (layout_.ar >= 0) bounds_.push_back({layout_.ar, -mn.radial_accel_max_mps2, mn.radial_accel_max_mps2});
}

Session::PredictionStep Session::predict_step(double dt, double u, double u_sigma, bool control, bool steps) const {
  PredictionStep step;
  // The filter's speed state is the step speed w; the motion models move the position with the
  // walked speed k w (k the step-length scale). They run on x with w replaced by k w, and the
  // prediction is mapped back to w at the predicted k. So the step counter measures a state
  // linearly and the product k w appears only here. (A step measurement v / k, nonlinear and
  // updated with every epoch's noisy step count, biased the learned scale upward by about 3 %
  // over the Vienna walk, which put the position ahead in every GNSS gap.)
  const StateVector x = to_walked_speed(layout_, ekf_.x());
  // The magnetic disturbance: d+ = phi d + w, w ~ N(0, (1 - phi^2) sigma^2), phi = exp(-dt / tau),
  // or exp(-walked / length) for a field that belongs to the place (the walked distance from the
  // estimated speed, taken as known in F, as the motion models take dt).
  const int d = layout_.disturbance;
  const MagneticDisturbanceProfile& mag = opt_.stochastic.magnetic;
  const double walked_m = std::abs(x(layout_.v)) * dt;
  const double phi = d >= 0 ? disturbance_persistence(mag, dt, walked_m) : 1.0;
  const double q_w = d >= 0 ? (1.0 - phi * phi) * mag.sigma_rad * mag.sigma_rad : 0.0;
  bool disturbance_done = false;
  if (opt_.motion_model == MotionModelKind::circular) {
    const CircularMotionModel m(layout_, opt_.motion_noise);
    step.x = m.f(x, dt);
    step.F = m.jacobian(x, dt);
    step.Q = m.process_noise(x, dt);
  } else {
    const CausalMotionModel m(layout_, opt_.motion_noise);
    // A measured turn of a magnetic control compass is the heading's turn plus the disturbance's
    // change d+ - d = (phi - 1) d + w: the turn walked is u - (phi - 1) d - w. A gyroscope does not
    // see the disturbance; its turn is the walked turn plus its rate bias times dt.
    const bool gyro = opt_.stochastic.compass[opt_.control_compass].gyroscope;
    const bool coupled = control && d >= 0 && !gyro;
    const int b = control ? layout_.rate_bias : -1;
    double um = coupled ? u + (1.0 - phi) * x(d) : u;
    if (b >= 0) um -= x(b) * dt;
    step.x = m.f(x, dt, um);
    step.F = m.jacobian(x, dt, um);
    step.Q = m.process_noise(x, dt, um, u_sigma);
    if (b >= 0) step.F.col(b) -= dt * m.control_jacobian(x, dt, um);
    if (coupled) {
      const StateVector gu = m.control_jacobian(x, dt, um);
      step.F.col(d) += (1.0 - phi) * gu;
      StateVector gw = -gu;
      gw(d) = 1.0;
      step.Q.noalias() += q_w * gw * gw.transpose();
      disturbance_done = true;
    }
  }
  if (d >= 0) {
    step.x(d) = phi * x(d);
    step.F(d, d) = phi;
    if (!disturbance_done) step.Q(d, d) += q_w;
  }
  lowpass_transition(layout_, {opt_.stochastic.compass[0].lag_s, opt_.stochastic.compass[1].lag_s}, dt, step.x, step.F,
                     step.Q);
  augmented_transition(layout_, aug_noise_, dt, step.x, step.F, step.Q);
  // The compass offsets that change with the place (a building's field): per metre walked.
  for (int c = 0; c < kSensorSlots; ++c)
    step.Q(layout_.offset[c], layout_.offset[c]) += opt_.stochastic.compass[c].offset_drift_rad2_per_m * walked_m;
  if (layout_.rate_bias >= 0) step.Q(layout_.rate_bias, layout_.rate_bias) += kRateBiasDriftRad2PerS3 * dt;
  from_walked_speed(layout_, ekf_.x(), step.x, step.F, step.Q, steps);
  return step;
}

Prediction Session::make_prediction(const StateVector& x, const StateMatrix& P) const {
  Prediction p;
  p.valid = true;
  p.y_east_m = x(layout_.y);
  p.x_north_m = x(layout_.x);
  p.cov_yy_m2 = P(layout_.y, layout_.y);
  p.cov_yx_m2 = P(layout_.y, layout_.x);
  p.cov_xx_m2 = P(layout_.x, layout_.x);
  p.heading_rad = x(layout_.alpha);
  p.heading_sigma_rad = std::sqrt(P(layout_.alpha, layout_.alpha));
  p.speed_mps = walked_speed_mps(x, layout_);
  p.speed_sigma_mps = walked_speed_sigma_mps(x, P, layout_);
  for (int r = 0; r < kSensorSlots; ++r) {
    // The EKF's GNSS model: position + the receiver's bias states (GnssPositionMeasurement).
    const int be = layout_.bias_e[r], bn = layout_.bias_n[r];
    if (be < 0 || bn < 0) continue;
    const int y = layout_.y, xn = layout_.x;
    GnssPrediction& g = p.gnss[r];
    g.valid = true;
    g.y_east_m = x(y) + x(be);
    g.x_north_m = x(xn) + x(bn);
    g.cov_yy_m2 = P(y, y) + 2.0 * P(y, be) + P(be, be);
    g.cov_xx_m2 = P(xn, xn) + 2.0 * P(xn, bn) + P(bn, bn);
    g.cov_yx_m2 = P(y, xn) + P(y, bn) + P(be, xn) + P(be, bn);
  }
  for (int c = 0; c < kSensorSlots; ++c) {
    p.compass_offset_rad[c] = x(layout_.offset[c]);
    p.compass_offset_sigma_rad[c] = std::sqrt(P(layout_.offset[c], layout_.offset[c]));
    StateVector h = StateVector::Zero(layout_.size);  // the compass's measurement row
    h(layout_.lowpass[c] >= 0 ? layout_.lowpass[c] : layout_.alpha) = 1.0;
    if (layout_.lowpass[c] < 0 && layout_.disturbance >= 0 && !opt_.stochastic.compass[c].gyroscope)
      h(layout_.disturbance) = 1.0;
    h(layout_.offset[c]) = 1.0;
    p.compass_predicted_rad[c] = wrap_angle_rad(h.dot(x));
    p.compass_predicted_sigma_rad[c] = std::sqrt(std::max(h.dot(P * h), 0.0));
  }
  return p;
}

void Session::initialise(const Epoch& epoch, const std::vector<LocalFix>& fixes, const PrefilterOutput& verdicts,
                         Estimate& est) {
  double y = 0, x = 0, var = 0;
  bool have = false;
  if (epoch.anchor) {
    const LocalPoint p = frame_->to_local(epoch.anchor->lat_deg, epoch.anchor->lon_deg);
    y = p.y_east_m, x = p.x_north_m;
    var = 0.5 * epoch.anchor->sigma_m * epoch.anchor->sigma_m;
    have = true;
  } else {
    double best = INFINITY;
    for (const LocalFix& f : fixes) {
      const ReadingDecision& d = verdicts.gnss[f.receiver];
      if (d.verdict == Verdict::reject || !(d.sigma < best)) continue;
      best = d.sigma;
      y = f.y_east_m, x = f.x_north_m, var = d.sigma * d.sigma;
      have = true;
    }
  }
  if (!have) return;
  init_fix_receiver_ = -1;
  init_compass_ = -1;
  const StateLayout& s = layout_;
  StateVector x0 = StateVector::Zero(s.size);
  StateMatrix P0 = StateMatrix::Zero(s.size, s.size);
  x0(s.y) = y, x0(s.x) = x;
  P0(s.y, s.y) = var, P0(s.x, s.x) = var;
  // Heading from the first accepted compass, else unknown (a quarter turn 1-sigma).
  P0(s.alpha, s.alpha) = (kPi / 2) * (kPi / 2);
  for (int c = 0; c < kSensorSlots; ++c) {
    const CompassReading* r = find_compass(epoch, c);
    if (opt_.stochastic.compass[c].gyroscope) continue;  // only its turns mean something
    if (r && verdicts.compass[c].verdict != Verdict::reject) {
      x0(s.alpha) = r->azimuth_rad;
      P0(s.alpha, s.alpha) = opt_.initial_heading_sigma_rad * opt_.initial_heading_sigma_rad;
      init_compass_ = c;
      break;
    }
  }
  P0(s.v, s.v) = opt_.initial_speed_sigma_mps * opt_.initial_speed_sigma_mps;
  if (s.ar >= 0) P0(s.ar, s.ar) = 0.25;
  for (int r = 0; r < kSensorSlots; ++r) {
    const double b2 = aug_noise_.gnss_bias_sigma_m[r] * aug_noise_.gnss_bias_sigma_m[r];
    P0(s.bias_e[r], s.bias_e[r]) = b2;
    P0(s.bias_n[r], s.bias_n[r]) = b2;
  }
  // The first fix's own error is its bias: correlate position and that receiver's bias.
  if (!epoch.anchor) {
    for (const LocalFix& f : fixes) {
      if (verdicts.gnss[f.receiver].verdict == Verdict::reject || f.y_east_m != y || f.x_north_m != x) continue;
      // The fix's error is its receiver's slowly varying part plus white noise: the position starts
      // with the fix's variance and is anti-correlated with that receiver's error state.
      const int r = f.receiver;
      const double w = opt_.stochastic.gnss[r].white_sigma_m;
      const double b2 = std::max(var - w * w, 0.01);
      aug_noise_.gnss_bias_sigma_m[r] = aug_noise_.previous_gnss_bias_sigma_m[r] = std::sqrt(b2);
      P0(s.bias_e[r], s.bias_e[r]) = P0(s.bias_n[r], s.bias_n[r]) = b2;
      P0(s.y, s.bias_e[r]) = P0(s.bias_e[r], s.y) = -b2;
      P0(s.x, s.bias_n[r]) = P0(s.bias_n[r], s.x) = -b2;
      P0(s.y, s.y) = P0(s.x, s.x) = std::max(var, b2 + 1e-4);
      init_fix_receiver_ = r;
      break;
    }
  }
  for (int c = 0; c < kSensorSlots; ++c) {
    const double o = opt_.stochastic.compass[c].offset_sigma_rad;
    P0(s.offset[c], s.offset[c]) = std::max(o * o, 1e-8);
  }
  const double d2 = opt_.stochastic.magnetic.sigma_rad * opt_.stochastic.magnetic.sigma_rad;
  if (s.disturbance >= 0) P0(s.disturbance, s.disturbance) = d2;
  for (int c = 0; c < kSensorSlots; ++c) {
    const int l = s.lowpass[c];
    if (l < 0) continue;
    x0(l) = x0(s.alpha);  // the low-pass shows heading + disturbance
    P0(l, l) = P0(s.alpha, s.alpha) + 1e-4;
    P0(l, s.alpha) = P0(s.alpha, l) = P0(s.alpha, s.alpha);
    if (s.disturbance >= 0) {
      P0(l, l) += d2;
      P0(l, s.disturbance) = P0(s.disturbance, l) = d2;
    }
  }
  if (s.rate_bias >= 0) {
    const double b = opt_.stochastic.compass[opt_.control_compass].rate_bias_sigma_radps;
    P0(s.rate_bias, s.rate_bias) = b * b;
  }
  x0(s.scale) = 1.0;
  const double sc = opt_.estimate_step_scale ? opt_.stochastic.steps.scale_sigma : 1e-6;
  P0(s.scale, s.scale) = sc * sc;
  ekf_.reset(s, x0, P0);
  ++segment_;
  last_position_update_t_s_ = epoch.t_s;
  add_flag(est, "FILTER_INITIALISED");
  if (opt_.keep_history) {
    FilterStep st;
    st.t_s = epoch.t_s;
    st.segment = segment_;
    st.x_pred = st.x_filt = x0;
    st.P_pred = st.P_filt = ekf_.P();
    st.F = StateMatrix::Identity(s.size, s.size);
    history_.push_back(std::move(st));
  }
}

Estimate Session::process(const Epoch& epoch) {
  last_decisions_.clear();
  Estimate est;
  est.t_s = epoch.t_s;
  est.seq = epoch.seq;
  if (!std::isfinite(epoch.t_s) || (last_t_s_ && epoch.t_s < *last_t_s_)) {
    add_flag(est, std::isfinite(epoch.t_s) ? "TIME_BACKWARDS" : "TIME_INVALID");
    fill_estimate(est);
    return est;
  }
  // A reading with a non-finite value is left out, as if it had not been sent (a NaN azimuth
  // would otherwise reach the prediction as the control turn and reset the filter every epoch).
  if (Epoch clean; drop_non_finite(epoch, clean)) {
    Estimate e = process(clean);
    add_flag(e, "READING_INVALID");
    e.reasons.push_back({"READING_INVALID", "session.input", "epoch",
                         "a reading with a value that is not a finite number was left out"});
    return e;
  }
  EpochPass pass;
  pass.dt_s = last_t_s_ ? epoch.t_s - *last_t_s_ : 0.0;
  ensure_frame(epoch);
  pass.fixes = project_fixes(epoch);
  track_compass_lag(epoch, pass.dt_s);

  const Prediction prediction = predict_tentatively(epoch, pass);
  const PrefilterInput in{epoch, pass.fixes, prediction, know_, opt_.stochastic, pass.dt_s};
  pass.verdicts = prefilter_->assess(in);
  if (record_decisions_) last_decisions_ = encode_prefilter_record(pass.verdicts);
  est.situation = pass.verdicts.situation;
  est.flags = pass.verdicts.flags;
  est.reasons = pass.verdicts.reasons;
  hint_wrong_units(frame_, know_, epoch, est);

  finalise_prediction(pass, est);
  // Whether the filter runs on from before this epoch: not when the prediction reset it (a failed
  // predict) and it starts again below, in this same epoch, which then is its first.
  const bool was_initialised = ekf_.initialised();
  if (!ekf_.initialised() && frame_) initialise(epoch, pass.fixes, pass.verdicts, est);
  pass.fresh = ekf_.initialised() && !was_initialised;
  if (ekf_.initialised()) {
    apply_updates(epoch, pass, est);
    enforce_bounds_and_health(est);
  }
  record_history(epoch, pass);
  if (opt_.track_floor) update_floor(floor_tracker_, epoch, pass.verdicts, know_, est);
  remember(epoch, pass);
  fill_estimate(est);
  set_mode(epoch, pass, est);
  return est;
}

void Session::ensure_frame(const Epoch& epoch) {
  // Local frame: configured origin, else the first anchor, else the first fix.
  if (frame_) return;
  if (epoch.anchor)
    frame_.emplace(epoch.anchor->lat_deg, epoch.anchor->lon_deg, 0.0);
  else if (!epoch.gnss.empty())
    frame_.emplace(epoch.gnss.front().lat_deg, epoch.gnss.front().lon_deg, 0.0);
}

std::vector<LocalFix> Session::project_fixes(const Epoch& epoch) const {
  std::vector<LocalFix> fixes;
  if (!frame_) return fixes;
  fixes.reserve(epoch.gnss.size());
  for (const GnssFix& g : epoch.gnss) {
    if (g.receiver < 0 || g.receiver >= kSensorSlots) continue;  // values are finite (drop_non_finite)
    const LocalPoint p = frame_->to_local(g.lat_deg, g.lon_deg);
    const double acc =
        g.accuracy_m && *g.accuracy_m > 0 ? *g.accuracy_m : opt_.stochastic.gnss[g.receiver].default_accuracy_m;
    fixes.push_back({g.receiver, p.y_east_m, p.x_north_m, acc});
  }
  return fixes;
}

void Session::track_compass_lag(const Epoch& epoch, double dt) {
  // Lag of the slow compasses: turns seen by the fastest compass (beyond its noise) decay with
  // each slow compass's time constant.
  int fast = -1;
  for (int c = 0; c < kSensorSlots; ++c)
    if (opt_.stochastic.compass[c].lag_s <= 0 && find_compass(epoch, c)) fast = c;
  double turn_rad = 0.0;
  if (fast >= 0 && know_.last_compass_rad[fast]) {
    const double noise = 3.0 * std::sqrt(2.0) * opt_.stochastic.compass[fast].sigma_walking_rad;
    turn_rad = std::max(
        std::abs(wrap_angle_rad(find_compass(epoch, fast)->azimuth_rad - *know_.last_compass_rad[fast])) - noise, 0.0);
  }
  for (int c = 0; c < kSensorSlots; ++c) {
    const double lag_s = opt_.stochastic.compass[c].lag_s;
    // A compass whose low-pass is a filter state needs no extra sigma for its lag.
    const bool modelled = layout_.lowpass[c] >= 0;
    know_.compass_lag_error_rad[c] =
        lag_s > 0 && dt > 0 && !modelled ? std::exp(-dt / lag_s) * (know_.compass_lag_error_rad[c] + turn_rad) : 0.0;
  }
}

Prediction Session::predict_tentatively(const Epoch& epoch, EpochPass& pass) const {
  // Tentative prediction (control compass assumed usable) for the prefilter.
  const bool causal = opt_.motion_model == MotionModelKind::causal;
  pass.control = causal ? find_compass(epoch, opt_.control_compass) : nullptr;
  pass.u_sigma_rad = std::sqrt(2.0) * opt_.stochastic.compass[opt_.control_compass].sigma_walking_rad;
  if (pass.control && last_control_azimuth_rad_)
    pass.u_rad = wrap_angle_rad(pass.control->azimuth_rad - *last_control_azimuth_rad_);
  pass.u_known = pass.control && last_control_azimuth_rad_;
  // The step speed can be measured in this epoch: the scale is coupled to the walked speed.
  // On stairs a step's length is the stair's going, so the scale is held. The tentative prediction
  // takes the previous epoch's situation; finalise_prediction follows this epoch's.
  pass.steps_counted = epoch.steps.has_value() && know_.last_step_count.has_value();
  pass.steps_measured = pass.steps_counted && !know_.on_stairs;
  Prediction prediction;
  if (ekf_.initialised() && pass.dt_s > 0) {
    pass.step = predict_step(pass.dt_s, pass.u_rad, pass.u_known ? pass.u_sigma_rad : opt_.unknown_turn_sigma_rad,
                             pass.u_known, pass.steps_measured);
    if (prefilter_->reads_prediction())
      prediction = make_prediction(pass.step->x, pass.step->F * ekf_.P() * pass.step->F.transpose() + pass.step->Q);
  } else if (ekf_.initialised() && prefilter_->reads_prediction()) {
    prediction = make_prediction(ekf_.x(), ekf_.P());
  }
  return prediction;
}

void Session::finalise_prediction(EpochPass& pass, Estimate& est) {
  // Without an accepted control reading the turn is unknown.
  const bool causal = opt_.motion_model == MotionModelKind::causal;
  const double dt = pass.dt_s;
  if (ekf_.initialised() && dt > 0) {
    const ReadingDecision& cd = pass.verdicts.compass[opt_.control_compass];
    const bool control_ok = pass.control && cd.verdict != Verdict::reject;
    const bool coupled = pass.steps_counted && pass.verdicts.situation.vertical != Vertical::stairs;
    const bool recoupled = coupled != pass.steps_measured;
    pass.steps_measured = coupled;
    if (causal && (!control_ok || !pass.u_known)) {
      pass.step = predict_step(dt, 0.0, opt_.unknown_turn_sigma_rad, false, pass.steps_measured);
    } else if (causal && cd.sigma > 0 && std::abs(std::sqrt(2.0) * cd.sigma - pass.u_sigma_rad) > 1e-12) {
      // The prefilter chose this reading's sigma (down-weighted, or standing still): the turn,
      // a difference of two readings, carries about sqrt(2) times it.
      pass.step = predict_step(dt, pass.u_rad, std::sqrt(2.0) * cd.sigma, true, pass.steps_measured);
    } else if (recoupled) {  // stairs began or ended in this epoch
      pass.step = predict_step(dt, pass.u_rad, pass.u_known ? pass.u_sigma_rad : opt_.unknown_turn_sigma_rad,
                               pass.u_known, pass.steps_measured);
    }
    if (!ekf_.predict(pass.step->x, pass.step->F, pass.step->Q)) {
      ekf_.clear();
      ++resets_;
      add_flag(est, "FILTER_RESET");
    }
    aug_noise_.previous_gnss_bias_sigma_m = aug_noise_.gnss_bias_sigma_m;
    if (opt_.keep_history) pass.F_total = pass.step->F;
    if (causal && pass.control) {  // the control reading, used as the turn or not
      est.readings.push_back({slot_name("compass", opt_.control_compass), cd.verdict, cd.sigma,
                              control_ok && pass.u_known, std::nullopt, 0.0});
    }
  }
  // The prediction, kept only for the smoother's history (a live session keeps none, and a
  // 15 x 15 copy per epoch is not free).
  if (opt_.keep_history && ekf_.initialised()) pass.x_pred = ekf_.x(), pass.P_pred = ekf_.P();
}

void Session::apply_updates(const Epoch& epoch, EpochPass& pass, Estimate& est) {
  // In the epoch that initialises the filter, the readings that set the start are not used twice.
  const int skip_fix = pass.fresh ? init_fix_receiver_ : -1;
  const int skip_compass = pass.fresh ? init_compass_ : -1;
  const bool skip_anchor = pass.fresh && epoch.anchor.has_value();
  const PrefilterOutput& verdicts = pass.verdicts;
  if (!skip_anchor && epoch.anchor) {
    if (std::optional<ReadingOutcome> out = update_anchor(ekf_, layout_, *frame_, *epoch.anchor)) {
      if (out->used) last_position_update_t_s_ = epoch.t_s;
      est.readings.push_back(std::move(*out));
    }
  }
  for (const LocalFix& f : pass.fixes) {
    if (f.receiver == skip_fix) continue;
    GnssUpdate g = gnss_.update(ekf_, layout_, f, verdicts.gnss[f.receiver], opt_.stochastic.gnss[f.receiver],
                                epoch.t_s, opt_.gate_probability, know_, est);
    if (g.bias_sigma_m) aug_noise_.gnss_bias_sigma_m[f.receiver] = *g.bias_sigma_m;
    // Process noise of this step: the smoother must see it in the prediction's covariance too.
    pass.escape_inflation_m2 += g.escape_inflation_m2;
    if (g.outcome.used) last_position_update_t_s_ = epoch.t_s;
    est.readings.push_back(std::move(g.outcome));
  }
  // Compass observations (model (b): all but the control compass).
  const bool causal = opt_.motion_model == MotionModelKind::causal;
  for (const CompassReading& c : epoch.compass) {
    if (c.sensor < 0 || c.sensor >= kSensorSlots) continue;
    if ((causal && c.sensor == opt_.control_compass) || c.sensor == skip_compass) continue;
    // A gyroscope's integrated heading is no absolute heading: only its turns are used (model (b)).
    if (opt_.stochastic.compass[c.sensor].gyroscope) continue;
    est.readings.push_back(update_compass(ekf_, layout_, c, verdicts.compass[c.sensor], opt_.gate_probability, est));
  }
  // Steps: speed, or standstill.
  if (epoch.steps && know_.last_step_count && pass.dt_s > 0) {
    const StepsReading reading{epoch.steps->count - *know_.last_step_count,
                               step_count_span_s(epoch.t_s, pass.dt_s, know_), epoch.steps->step_length_m};
    const StepProfile& sp = opt_.stochastic.steps;
    const StepsUpdateOptions o{sp.step_length_m, opt_.standstill_speed_sigma_mps, opt_.gate_probability,
                               sp.stair_going_m, sp.stair_going_sigma_m};
    est.readings.push_back(update_steps(ekf_, layout_, reading, verdicts.steps, verdicts.situation, o));
  }
}

void Session::enforce_bounds_and_health(Estimate& est) {
  // Physical bounds of a person on foot (the aliasing of a_r / v into whole turns, and
  // runaway speeds, cannot then arise).
  for (const StateBound& b : state_bounds()) ekf_.constrain(b);
  if (!ekf_.healthy()) {
    ekf_.clear();
    ++resets_;
    add_flag(est, "FILTER_RESET");
    est.reasons.push_back({"FILTER_RESET", "filter.health", "epoch",
                           "the filter's covariance broke down; it starts again from the next fix"});
  }
}

void Session::record_history(const Epoch& epoch, const EpochPass& pass) {
  if (!opt_.keep_history || !ekf_.initialised()) return;
  if (pass.fresh && !history_.empty()) {
    history_.back().x_filt = ekf_.x();  // the start, with this epoch's other readings applied
    history_.back().P_filt = ekf_.P();
  }
  if (pass.fresh || !(pass.dt_s > 0)) return;
  FilterStep& st = history_.emplace_back();  // written in place: a step is about 5.6 KB
  st.t_s = epoch.t_s;
  st.segment = segment_;
  st.x_pred = pass.x_pred;
  st.P_pred = pass.P_pred;
  st.P_pred(layout_.y, layout_.y) += pass.escape_inflation_m2;
  st.P_pred(layout_.x, layout_.x) += pass.escape_inflation_m2;
  st.F = pass.F_total;
  st.x_filt = ekf_.x();
  st.P_filt = ekf_.P();
}

void Session::remember(const Epoch& epoch, const EpochPass& pass) {
  // Per-session knowledge for the next epoch. The control turn is formed from two consecutive
  // accepted readings only: over a gap the other compass (or GNSS) has already moved the heading,
  // and a turn spanning the gap would be counted twice.
  if (pass.control && pass.verdicts.compass[opt_.control_compass].verdict != Verdict::reject)
    last_control_azimuth_rad_ = pass.control->azimuth_rad;
  else
    last_control_azimuth_rad_.reset();
  for (const CompassReading& c : epoch.compass)
    if (c.sensor >= 0 && c.sensor < kSensorSlots) know_.last_compass_rad[c.sensor] = c.azimuth_rad;
  for (const PressureReading& p : epoch.pressure)
    if (p.sensor >= 0 && p.sensor < kSensorSlots) know_.last_pressure_hpa[p.sensor] = p.pressure_hpa;
  know_.on_stairs = pass.verdicts.situation.vertical == Vertical::stairs;
  if (epoch.steps) {
    if (!know_.last_step_count || epoch.steps->count != *know_.last_step_count) know_.last_step_t_s = epoch.t_s;
    know_.last_step_count = epoch.steps->count;
    know_.last_step_count_t_s = epoch.t_s;
  }
  know_.last_epoch_t_s = epoch.t_s;
  ++know_.epochs_seen;
  last_t_s_ = epoch.t_s;
}

void Session::set_mode(const Epoch& epoch, const EpochPass& pass, Estimate& est) const {
  if (!est.valid) return;
  if (pass.verdicts.situation.standstill)
    est.mode = EstimateMode::standstill;
  else if (epoch.t_s - last_position_update_t_s_ <= opt_.fused_window_s)
    est.mode = EstimateMode::fused;
  else
    est.mode = EstimateMode::dead_reckoning;
  if (est.mode == EstimateMode::dead_reckoning) add_flag(est, "DEAD_RECKONING");
}

void Session::fill_estimate(Estimate& est) const {
  if (!ekf_.initialised() || !frame_) {
    est.valid = false;
    est.mode = EstimateMode::uninitialised;
    return;
  }
  est.valid = true;
  set_estimate_state(est, ekf_.x(), ekf_.P(), layout_, *frame_);
}

void set_estimate_state(Estimate& est, const StateVector& x, const StateMatrix& P, const StateLayout& s,
                        const LocalFrame& frame) {
  est.y_east_m = x(s.y);
  est.x_north_m = x(s.x);
  const GeoPoint g = frame.to_geo(est.y_east_m, est.x_north_m);
  est.lat_deg = g.lat_deg;
  est.lon_deg = g.lon_deg;
  est.cov_yy_m2 = P(s.y, s.y);
  est.cov_yx_m2 = P(s.y, s.x);
  est.cov_xx_m2 = P(s.x, s.x);
  est.sigma_m = std::sqrt(est.cov_yy_m2 + est.cov_xx_m2);
  est.heading_rad = x(s.alpha);
  est.heading_sigma_rad = std::sqrt(P(s.alpha, s.alpha));
  est.speed_mps = walked_speed_mps(x, s);
  est.speed_sigma_mps = walked_speed_sigma_mps(x, P, s);
}

}  // namespace wikaf::engine
