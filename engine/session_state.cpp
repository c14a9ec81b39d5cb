#include "engine/session_state.hpp"

#include "engine/byte_codec.hpp"

#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <utility>

namespace wikaf::engine {

namespace {

using bytes::Reader;
using bytes::Writer;

constexpr char kMagic[4] = {'W', 'K', 'S', 'S'};
constexpr std::size_t kHeaderBytes = 4 + 4 + 8 + 8;  ///< magic, version, options hash, body length
constexpr std::size_t kChecksumBytes = 8;
/// Counters (resets, segments, refusals in a row) beyond this are refused: they only grow by one
/// per epoch, and a bound keeps their increments from overflowing.
constexpr std::int64_t kMaxCounter = std::int64_t{1} << 30;
/// Floors beyond this are refused (anchors carry -200..300); it keeps floor arithmetic in range.
constexpr std::int64_t kMaxFloor = 100000;
/// Step counts beyond this are refused: differences of two stay within 64 bits.
constexpr std::int64_t kMaxStepCount = std::int64_t{1} << 62;

std::uint64_t fnv1a(std::string_view bytes, std::uint64_t h = 0xcbf29ce484222325ULL) {
  for (const char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 0x100000001b3ULL;
  }
  return h;
}

// --- the options' hash: every field in declaration order ---

void put(Writer& w, const GnssReceiverProfile& p) {
  for (double v : {p.default_accuracy_m, p.min_accuracy_m, p.white_sigma_m, p.bias_tau_s, p.accuracy_scale}) w.f64(v);
}
void put(Writer& w, const CompassProfile& p) {
  for (double v : {p.sigma_walking_rad, p.sigma_static_rad, p.lag_s, p.offset_sigma_rad, p.offset_drift_rad2_per_m})
    w.f64(v);
  w.flag(p.gyroscope);
  w.f64(p.rate_bias_sigma_radps);
}
void put(Writer& w, const StochasticModel& m) {
  w.text(m.profile);
  for (const auto& g : m.gnss) put(w, g);
  for (const auto& c : m.compass) put(w, c);
  for (const auto& b : m.barometer) w.f64(b.sigma_m);
  for (double v : {m.steps.step_length_m, m.steps.step_length_sigma_m, m.steps.scale_sigma, m.steps.standstill_after_s,
                   m.steps.stair_going_m, m.steps.stair_going_sigma_m})
    w.f64(v);
  w.f64(m.magnetic.sigma_rad);
  w.f64(m.magnetic.tau_s);
  w.f64(m.magnetic.correlation_length_m);
}
void put(Writer& w, const Characteristic& c) {
  w.i64(static_cast<std::int64_t>(c.model));
  w.flag(c.has_offset);
  for (int i = 0; i < 3; ++i) w.f64(c.coefficients[i]);
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) w.f64(c.covariance(r, k));
  for (int i = 0; i < 3; ++i) w.f64(c.t_values[i]);
  for (double v : {c.t_critical, c.residual_rms_hpa, c.sigma0_hpa}) w.f64(v);
  for (int v : {c.degrees_of_freedom, c.readings, c.levels}) w.i64(v);
  w.f64(c.reference_height_m);
  w.f64(c.reference_pressure_hpa);
}
void put(Writer& w, const FloorTrackerOptions& f) {
  w.f64(f.default_floor_height_m);
  w.u64(f.levels.size());
  for (const LevelHeight& l : f.levels) w.i64(l.ordinal), w.f64(l.height_m);
  w.flag(f.characteristic.has_value());
  if (f.characteristic) put(w, *f.characteristic);
  w.i64(static_cast<std::int64_t>(f.formula));
  for (double v : {f.air.temperature_c, f.air.relative_humidity_pct, f.air.latitude_deg, f.air.mean_height_m}) w.f64(v);
  w.flag(f.use_reading_temperature);
  for (double v : {f.hysteresis_m, f.min_dwell_s, f.max_transition_sigma_m, f.capable_timeout_s}) w.f64(v);
  for (double v : f.default_sigma_m) w.f64(v);
  for (double v :
       {f.vertical_accel_psd_m2ps3, f.initial_height_sigma_m, f.initial_speed_sigma_mps, f.max_gap_s, f.rezero_gate_m,
        f.rezero_max_speed_mps, f.rezero_settle_s, f.rezero_tau_standing_s, f.rezero_tau_walking_s, f.align_tau_s,
        f.drift_sigma_mps, f.default_level_sigma_m, f.vertical_speed_average_tau_s})
    w.f64(v);
  w.opt_int(f.initial_floor ? std::optional<std::int64_t>(*f.initial_floor) : std::nullopt);
}

using LayoutFields = std::array<std::int64_t, 18>;
LayoutFields layout_fields(const StateLayout& s) {
  return {s.y,          s.x,          s.alpha,       s.v,         s.ar,        s.bias_e[0],
          s.bias_e[1],  s.bias_n[0],  s.bias_n[1],   s.offset[0], s.offset[1], s.scale,
          s.lowpass[0], s.lowpass[1], s.disturbance, s.rate_bias, s.size,      s.kinematic_size};
}
void put(Writer& w, const StateLayout& s) {
  for (std::int64_t v : layout_fields(s)) w.i64(v);
}
LayoutFields get_layout(Reader& r) {
  LayoutFields f{};
  for (std::int64_t& v : f) v = r.i64();
  return f;
}

void put_fix(Writer& w, const SessionKnowledge::Fix& f) {
  w.flag(f.valid);
  for (double v : {f.t_s, f.y_east_m, f.x_north_m}) w.f64(v);
}
SessionKnowledge::Fix get_fix(Reader& r) {
  SessionKnowledge::Fix f;
  f.valid = r.flag();
  f.t_s = r.f64();
  f.y_east_m = r.f64();
  f.x_north_m = r.f64();
  return f;
}

std::optional<int> to_int_opt(const std::optional<std::int64_t>& v) {
  return v ? std::optional<int>(static_cast<int>(*v)) : std::nullopt;
}
std::optional<std::int64_t> to_i64_opt(const std::optional<int>& v) {
  return v ? std::optional<std::int64_t>(*v) : std::nullopt;
}

}  // namespace

std::uint64_t session_options_hash(const SessionOptions& o) {
  Writer w;
  w.i64(static_cast<std::int64_t>(o.motion_model));
  put(w, o.stochastic);
  const MotionNoiseOptions& n = o.motion_noise;
  for (double v : {n.tangential_accel_sigma_mps2, n.radial_jerk_sigma_mps3, n.heading_rate_sigma_rad_s,
                   n.standstill_speed_mps, n.radial_accel_max_mps2, n.speed_max_mps})
    w.f64(v);
  w.f64(o.ekf.min_variance);
  w.f64(o.ekf.max_position_variance_m2);
  w.i64(o.control_compass);
  w.f64(o.unknown_turn_sigma_rad);
  w.f64(o.gate_probability);
  w.i64(o.gap_escape_rejections);
  for (double v :
       {o.fused_window_s, o.initial_speed_sigma_mps, o.initial_heading_sigma_rad, o.standstill_speed_sigma_mps})
    w.f64(v);
  for (bool b : {o.estimate_step_scale, o.model_compass_lag, o.model_magnetic_disturbance, o.keep_history}) w.flag(b);
  w.flag(o.origin.has_value());
  if (o.origin) w.f64(o.origin->lat_deg), w.f64(o.origin->lon_deg), w.f64(o.origin->height_m);
  w.flag(o.track_floor);
  put(w, o.floor);
  return fnv1a(w.bytes());
}

/// Reads and restores the private members of Session and its parts (the friend of each).
class SessionStateCodec {
 public:
  static void encode_body(const Session& s, Writer& w);
  /// Restores into s (a copy the caller discards on failure).
  static void decode_body(Reader& r, Session& s);

 private:
  static void put_ekf(const Ekf& e, Writer& w);
  static void get_ekf(Reader& r, const StateLayout& session_layout, Ekf& e);
  static void put_knowledge(const SessionKnowledge& k, Writer& w);
  static void get_knowledge(Reader& r, SessionKnowledge& k);
  static void put_floor(const FloorTracker& f, Writer& w);
  static void get_floor(Reader& r, FloorTracker& f);
  static void put_history(const std::vector<FilterStep>& h, Writer& w);
  static void get_history(Reader& r, Eigen::Index size, std::vector<FilterStep>& h);
};

void SessionStateCodec::put_ekf(const Ekf& e, Writer& w) {
  w.flag(e.initialised_);
  w.flag(e.covariance_checked_);
  put(w, e.layout_);
  w.vec(e.x_);
  w.mat(e.P_);
}

void SessionStateCodec::get_ekf(Reader& r, const StateLayout& session_layout, Ekf& e) {
  e.initialised_ = r.flag();
  e.covariance_checked_ = r.flag();
  // The filter's layout is the session's once it has been initialised, the default before.
  const LayoutFields stored = get_layout(r);
  if (stored == layout_fields(session_layout))
    e.layout_ = session_layout;
  else if (stored == layout_fields(StateLayout{}) && !e.initialised_)
    e.layout_ = StateLayout{};
  else
    r.fail("the filter's layout is not the options' layout");
  if (!r.ok()) return;
  // x and P: the layout's size once initialised; before, what a default-constructed or a cleared
  // filter holds (empty, or the session's size).
  const std::int64_t n = r.ranged(0, kMaxStates, "state size");
  if (r.ok() && n != 0 && n != session_layout.size) r.fail("state size is neither 0 nor the layout's");
  if (r.ok() && e.initialised_ && n != session_layout.size) r.fail("an initialised filter without its states");
  StateVector x(r.ok() ? n : 0);
  for (Eigen::Index i = 0; i < x.size(); ++i) x(i) = r.f64();
  e.x_ = x;
  e.P_ = r.mat(n, "P");
}

void SessionStateCodec::put_knowledge(const SessionKnowledge& k, Writer& w) {
  for (const auto& f : k.last_accepted_fix) put_fix(w, f);
  for (const auto& f : k.last_fix) put_fix(w, f);
  for (int v : k.consecutive_gnss_rejections) w.i64(v);
  for (const auto& v : k.last_compass_rad) w.opt(v);
  for (const auto& v : k.last_pressure_hpa) w.opt(v);
  for (double v : k.compass_lag_error_rad) w.f64(v);
  w.opt(k.reference_pressure_hpa);
  w.opt(k.vertical_speed_mps);
  w.flag(k.on_stairs);
  w.opt_int(k.last_step_count);
  w.f64(k.last_step_t_s);
  w.opt(k.last_step_count_t_s);
  w.f64(k.last_epoch_t_s);
  w.i64(k.epochs_seen);
}

void SessionStateCodec::get_knowledge(Reader& r, SessionKnowledge& k) {
  for (auto& f : k.last_accepted_fix) f = get_fix(r);
  for (auto& f : k.last_fix) f = get_fix(r);
  for (int& v : k.consecutive_gnss_rejections) v = r.small(0, kMaxCounter, "GNSS rejections in a row");
  for (auto& v : k.last_compass_rad) v = r.opt();
  for (auto& v : k.last_pressure_hpa) v = r.opt();
  for (double& v : k.compass_lag_error_rad) v = r.f64();
  k.reference_pressure_hpa = r.opt();
  k.vertical_speed_mps = r.opt();
  k.on_stairs = r.flag();
  k.last_step_count = r.opt_int(-kMaxStepCount, kMaxStepCount, "step count");
  k.last_step_t_s = r.f64();
  k.last_step_count_t_s = r.opt();
  k.last_epoch_t_s = r.f64();
  k.epochs_seen = r.ranged(0, kMaxStepCount, "epochs seen");
}

void SessionStateCodec::put_floor(const FloorTracker& f, Writer& w) {
  for (const auto& s : f.sensors_) {
    w.flag(s.initialised);
    for (double v : {s.reference_pressure_hpa, s.reference_height_m, s.offset_m}) w.f64(v);
  }
  w.flag(f.initialised_);
  for (double v : {f.t_s_, f.h_m_, f.v_mps_, f.v_average_mps_, f.started_t_s_, f.p_hh_, f.p_hv_, f.p_vv_}) w.f64(v);
  w.opt_int(to_i64_opt(f.floor_));
  w.opt_int(to_i64_opt(f.pending_floor_));
  w.i64(f.anchor_floor_);
  w.f64(f.last_zero_t_s_);
  w.f64(f.stable_since_t_s_);
  w.opt(f.last_capable_t_s_);
  w.opt(f.candidate_since_t_s_);
  w.opt(f.exit_t_s_);
  w.f64(f.previous_h_m_);
  w.f64(f.previous_t_s_);
}

void SessionStateCodec::get_floor(Reader& r, FloorTracker& f) {
  for (auto& s : f.sensors_) {
    s.initialised = r.flag();
    s.reference_pressure_hpa = r.f64();
    s.reference_height_m = r.f64();
    s.offset_m = r.f64();
  }
  f.initialised_ = r.flag();
  for (double* v : {&f.t_s_, &f.h_m_, &f.v_mps_, &f.v_average_mps_, &f.started_t_s_, &f.p_hh_, &f.p_hv_, &f.p_vv_})
    *v = r.f64();
  f.floor_ = to_int_opt(r.opt_int(-kMaxFloor, kMaxFloor, "floor"));
  f.pending_floor_ = to_int_opt(r.opt_int(-kMaxFloor, kMaxFloor, "pending floor"));
  f.anchor_floor_ = r.small(-kMaxFloor, kMaxFloor, "anchor floor");
  f.last_zero_t_s_ = r.f64();
  f.stable_since_t_s_ = r.f64();
  f.last_capable_t_s_ = r.opt();
  f.candidate_since_t_s_ = r.opt();
  f.exit_t_s_ = r.opt();
  f.previous_h_m_ = r.f64();
  f.previous_t_s_ = r.f64();
}

void SessionStateCodec::put_history(const std::vector<FilterStep>& h, Writer& w) {
  w.u64(h.size());
  for (const FilterStep& st : h) {
    w.f64(st.t_s);
    w.i64(st.segment);
    w.vec(st.x_pred);
    w.vec(st.x_filt);
    w.mat(st.P_pred);
    w.mat(st.P_filt);
    w.mat(st.F);
  }
}

void SessionStateCodec::get_history(Reader& r, Eigen::Index size, std::vector<FilterStep>& h) {
  const std::uint64_t count = r.u64();
  // Each step takes at least its t_s, segment and five sizes: a count the bytes cannot hold is refused
  // before anything is reserved.
  constexpr std::uint64_t kMinStepBytes = 8 * 2 + 8 * 2 + 8 * 6;
  if (r.ok() && count > r.remaining() / kMinStepBytes) r.fail("history longer than the bytes");
  if (!r.ok()) return;
  h.clear();
  h.reserve(count);
  for (std::uint64_t i = 0; i < count && r.ok(); ++i) {
    FilterStep st;
    st.t_s = r.f64();
    st.segment = r.small(0, kMaxCounter, "history segment");
    st.x_pred = r.vec(size, "history x_pred");
    st.x_filt = r.vec(size, "history x_filt");
    st.P_pred = r.mat(size, "history P_pred");
    st.P_filt = r.mat(size, "history P_filt");
    st.F = r.mat(size, "history F");
    h.push_back(std::move(st));
  }
}

void SessionStateCodec::encode_body(const Session& s, Writer& w) {
  put(w, s.layout_);
  put_ekf(s.ekf_, w);
  w.flag(s.frame_.has_value());
  const GeoPoint origin = s.frame_ ? s.frame_->origin() : GeoPoint{};
  for (double v : {origin.lat_deg, origin.lon_deg, origin.height_m}) w.f64(v);
  put_knowledge(s.know_, w);
  w.opt(s.last_control_azimuth_rad_);
  w.i64(s.init_fix_receiver_);
  w.i64(s.init_compass_);
  const GapEscape& g = s.gnss_.escape_;
  w.i64(g.rejections_);
  for (int v : g.consistent_) w.i64(v);
  for (const auto& inn : g.last_innovation_m_) w.f64(inn[0]), w.f64(inn[1]);
  for (double v : g.last_t_s_) w.f64(v);
  w.opt(s.last_t_s_);
  w.f64(s.last_position_update_t_s_);
  const AugmentedNoise& a = s.aug_noise_;
  for (const auto* arr : {&a.gnss_bias_sigma_m, &a.gnss_bias_tau_s, &a.previous_gnss_bias_sigma_m})
    for (double v : *arr) w.f64(v);
  w.f64(a.offset_drift_rad2_per_s);
  w.f64(a.scale_drift_per_s);
  put_floor(s.floor_tracker_, w);
  w.u64(s.bounds_.size());
  for (const StateBound& b : s.bounds_) w.i64(b.index), w.f64(b.low), w.f64(b.high), w.i64(b.times_index);
  put_history(s.history_, w);
  w.i64(s.segment_);
  w.i64(s.resets_);
}

void SessionStateCodec::decode_body(Reader& r, Session& s) {
  if (get_layout(r) != layout_fields(s.layout_) && r.ok()) r.fail("the layout differs from the options' layout");
  get_ekf(r, s.layout_, s.ekf_);
  const bool has_frame = r.flag();
  const double lat = r.f64(), lon = r.f64(), h = r.f64();
  if (r.ok() && has_frame && !(std::abs(lat) <= 90.0 && std::isfinite(lon) && std::isfinite(h)))
    r.fail("the frame's origin is not a place");
  if (r.ok()) {
    if (has_frame)
      s.frame_.emplace(lat, lon, h);
    else
      s.frame_.reset();
  }
  get_knowledge(r, s.know_);
  s.last_control_azimuth_rad_ = r.opt();
  s.init_fix_receiver_ = r.small(-1, kSensorSlots - 1, "initialising fix");
  s.init_compass_ = r.small(-1, kSensorSlots - 1, "initialising compass");
  GapEscape& g = s.gnss_.escape_;
  if (r.i64() != g.rejections_ && r.ok()) r.fail("gap-escape rejections differ from the options'");
  for (int& v : g.consistent_) v = r.small(0, kMaxCounter, "agreeing refusals");
  for (auto& inn : g.last_innovation_m_) inn[0] = r.f64(), inn[1] = r.f64();
  for (double& v : g.last_t_s_) v = r.f64();
  s.last_t_s_ = r.opt();
  s.last_position_update_t_s_ = r.f64();
  AugmentedNoise& a = s.aug_noise_;
  for (auto* arr : {&a.gnss_bias_sigma_m, &a.gnss_bias_tau_s, &a.previous_gnss_bias_sigma_m})
    for (double& v : *arr) v = r.f64();
  a.offset_drift_rad2_per_s = r.f64();
  a.scale_drift_per_s = r.f64();
  get_floor(r, s.floor_tracker_);
  // The bounds follow from the options: the stored ones must be those.
  const std::uint64_t n_bounds = r.u64();
  if (r.ok() && n_bounds != s.bounds_.size()) r.fail("a different number of state bounds");
  for (std::size_t i = 0; r.ok() && i < s.bounds_.size(); ++i) {
    const StateBound& b = s.bounds_[i];
    const std::int64_t index = r.i64();
    const double low = r.f64(), high = r.f64();
    const std::int64_t times = r.i64();
    if (r.ok() && (index != b.index || std::memcmp(&low, &b.low, sizeof low) != 0 ||
                   std::memcmp(&high, &b.high, sizeof high) != 0 || times != b.times_index))
      r.fail("state bound " + std::to_string(i) + " differs from the options'");
  }
  get_history(r, s.layout_.size, s.history_);
  s.segment_ = r.small(0, kMaxCounter, "segment");
  s.resets_ = r.small(0, kMaxCounter, "resets");
}

std::string encode_session_state(const Session& session) {
  Writer body;
  SessionStateCodec::encode_body(session, body);
  Writer w;
  w.bytes().append(kMagic, sizeof kMagic);
  w.u32(kSessionStateFormatVersion);
  w.u64(session_options_hash(session.options()));
  w.u64(body.bytes().size());
  w.bytes() += body.bytes();
  const std::uint64_t sum = fnv1a(w.bytes());
  w.u64(sum);
  return std::move(w.bytes());
}

std::optional<int> session_state_format_version(std::string_view bytes) {
  if (bytes.size() < 8 || bytes.substr(0, 4) != std::string_view(kMagic, 4)) return std::nullopt;
  Reader r(bytes.substr(4, 4));
  const std::uint32_t v = r.u32();
  if (v > static_cast<std::uint32_t>(std::numeric_limits<int>::max())) return std::nullopt;
  return static_cast<int>(v);
}

bool decode_session_state(std::string_view bytes, Session& session, std::string& error) {
  const std::optional<int> version = session_state_format_version(bytes);
  if (!version) {
    error = "not a session state (no header)";
    return false;
  }
  if (*version != kSessionStateFormatVersion) {
    error = "session state of format version " + std::to_string(*version) + ", this engine reads version " +
            std::to_string(kSessionStateFormatVersion);
    return false;
  }
  if (bytes.size() < kHeaderBytes + kChecksumBytes) {
    error = "session state truncated (" + std::to_string(bytes.size()) + " bytes)";
    return false;
  }
  Reader header(bytes.substr(8, kHeaderBytes - 8));
  const std::uint64_t options_hash = header.u64();
  const std::uint64_t body_length = header.u64();
  if (body_length != bytes.size() - kHeaderBytes - kChecksumBytes) {
    error = "session state of " + std::to_string(bytes.size()) + " bytes with a body length of " +
            std::to_string(body_length);
    return false;
  }
  Reader trailer(bytes.substr(bytes.size() - kChecksumBytes));
  if (trailer.u64() != fnv1a(bytes.substr(0, bytes.size() - kChecksumBytes))) {
    error = "session state checksum mismatch (corrupt)";
    return false;
  }
  if (options_hash != session_options_hash(session.options())) {
    error = "session state taken with other session options";
    return false;
  }
  Session restored = session;
  Reader r(bytes.substr(kHeaderBytes, body_length));
  SessionStateCodec::decode_body(r, restored);
  if (!r.finish("bytes after the state", "session state refused: ", error)) return false;
  session = std::move(restored);
  return true;
}

}  // namespace wikaf::engine
