#include "engine/device_profile.hpp"

#include "engine/units.hpp"

namespace wikaf::engine {

const char* to_string(DeviceProfile p) {
  switch (p) {
    case DeviceProfile::paper_table1: return "paper-table1";
    case DeviceProfile::phone: return "phone";
  }
  return "?";
}

bool parse_device_profile(const std::string& text, DeviceProfile& out, std::string& error) {
  if (text == "phone") return out = DeviceProfile::phone, true;
  if (text == "paper-table1") return out = DeviceProfile::paper_table1, true;
  error = "unknown device profile '" + text + "' (known: paper-table1, phone)";
  return false;
}

namespace {
/// The phone profile's compass offset random walk per metre walked: the offset may wander by its
/// own prior (20 degrees) over about 100 m of a building's field, (0.35 rad)^2 / 100 m.
constexpr double kPhoneOffsetDriftRad2PerM = 1e-3;
/// The correlation length of the building's field in the phone's rotation vector, m (see
/// session_options_for).
constexpr double kPhoneFieldCorrelationLengthM = 4.0;
}  // namespace

SessionOptions session_options_for(DeviceProfile profile, MotionModelKind model) {
  SessionOptions o;
  o.motion_model = model;
  if (profile == DeviceProfile::paper_table1) return o;
  // A handheld smartphone (GetSensorData through the phone adapter); every value is a property of
  // the device class, or, for the building's field, measured on the development walks' sensor data;
  // none is fitted to a walk's score.
  // Slot 0 is the gyroscope's integrated heading (the adapter's default): the control input of the
  // causal model, whose turns indoors are free of the building's field. 1 degree per reading covers
  // a phone gyroscope's noise and the tilt of its vertical over an epoch; its rate bias (a priori
  // 1 deg/s, the turn-on bias of a consumer MEMS gyroscope) is estimated. Slot 1 is the phone's own
  // fused orientation (gyro + magnetometer, so no extra lag at the adapter's epoch means), the
  // absolute heading. Both give the phone's forward direction, which differs from the walking
  // direction by how the phone is held (and, for the magnetometer, the declination and indoor
  // field): 10-20 degrees between the two compasses and the walk were seen on the IPIN 2023 dev
  // walks (e.g. -21 degrees learned on 03_rep01), far beyond the paper's 5 gon mounting prior, so
  // the offset prior is 20 degrees. Phone headings are noisier than the paper's HMR 3000.
  // Indoors that offset is not constant: the building bends the field differently from place to
  // place (on the IPIN 2023 dev walks the rotation vector's error against the walked direction
  // changes by 10-40 degrees from one corridor to the next and repeats where a walk comes back,
  // while the phone's tilt stays within a few degrees), so slot 1's offset random-walks with the
  // distance walked (kPhoneOffsetDriftRad2PerM), not with time: the field's slow part, over about
  // 100 m; its local part, over a few metres, is the disturbance state (below).
  StochasticModel& m = o.stochastic;
  m.profile = to_string(DeviceProfile::phone);
  m.compass[0] = {.sigma_walking_rad = deg_to_rad(1.0),
                  .sigma_static_rad = deg_to_rad(1.0),
                  .lag_s = 0.0,
                  .offset_sigma_rad = deg_to_rad(20.0),
                  .gyroscope = true,
                  .rate_bias_sigma_radps = deg_to_rad(1.0)};
  m.compass[1] = {.sigma_walking_rad = deg_to_rad(6.0),
                  .sigma_static_rad = deg_to_rad(2.0),
                  .lag_s = 0.0,
                  .offset_sigma_rad = deg_to_rad(20.0),
                  .offset_drift_rad2_per_m = kPhoneOffsetDriftRad2PerM};
  // GNSS: Android's accuracy (a 68 % radius) of 4-20 m indoors; 1.5 m of it is white, the rest is
  // the slowly varying part (multipath, the location provider's smoothing).
  m.gnss[0] = {.default_accuracy_m = 10.0, .min_accuracy_m = 3.0, .white_sigma_m = 1.5, .bias_tau_s = 30.0};
  m.gnss[1] = m.gnss[0];
  m.barometer[0] = {.sigma_m = 0.3};
  m.barometer[1] = {.sigma_m = 0.3};
  // Steps: the adapter's Weinberg lengths (K = 0.5 gives 0.55-0.7 m); a single step's length
  // varies by about 8 cm; the scale (10 % a priori) is learned against GNSS.
  m.steps = {.step_length_m = 0.65, .step_length_sigma_m = 0.08, .scale_sigma = 0.10};
  // The building's field bends the rotation vector (magnetometer-referenced) from place to place,
  // and the gyroscope's turns do not see it: a disturbance that belongs to the place, so it
  // decorrelates with the distance walked (and stays while the walker stands), not with time. Its
  // size and length are those of the rotation vector against the gyroscope's heading on the IPIN
  // 2023 development walks 01, 03, 24 and 52 (walking epochs; docs/results.md): their structure
  // functions reach 4-12 degrees at 1.5 m and 11-17 degrees at 8.5 m, and a Gauss-Markov angle of
  // 13 degrees r.m.s. over 4 m gives 7 and 12 degrees there (9 and 14 with the 6 degrees per
  // reading): one choice inside what the four walks allow, as no one walk pins both constants.
  // (The paper model's street disturbances, 7.2 gon with tau 2.3 s, come to 3 m at their 1.3 m/s.)
  m.magnetic = {.sigma_rad = deg_to_rad(13.0), .tau_s = 0.0, .correlation_length_m = kPhoneFieldCorrelationLengthM};
  o.initial_heading_sigma_rad = deg_to_rad(30.0);
  return o;
}

}  // namespace wikaf::engine
