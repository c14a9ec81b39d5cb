#include "tools/eval/log_eval.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "engine/smoother.hpp"
#include "engine/units.hpp"

namespace wikaf::app {

std::string log_name(const std::filesystem::path& log_path) { return log_path.stem().string(); }

const char* ipin2023_citation() {
  return "Data: Torres-Sospedra, J. et al., \"Datasets and Supporting Materials for the IPIN 2023 Competition "
         "Track 3 (Smartphone-based, off-site)\", Zenodo 2023, doi:10.5281/zenodo.8362205; recorded with "
         "GetSensorData: Gutierrez, J.D., Jimenez, A.R., Seco, F. et al., SoftwareX 19 (2022) 101186.";
}

std::vector<import::EstimateRow> to_estimate_rows(const std::vector<TrackRow>& rows) {
  std::vector<import::EstimateRow> out;
  out.reserve(rows.size());
  for (const TrackRow& r : rows) out.push_back({r.t_s, r.lat_deg, r.lon_deg, r.floor});
  return out;
}

SituationCounts& SituationCounts::operator+=(const SituationCounts& o) {
  epochs += o.epochs;
  standstill += o.standstill;
  gnss_none += o.gnss_none;
  gnss_little += o.gnss_little;
  magnetic += o.magnetic;
  running += o.running;
  stairs += o.stairs;
  lift += o.lift;
  vertical_between_floors += o.vertical_between_floors;
  floor_changes += o.floor_changes;
  floor_changes_seen += o.floor_changes_seen;
  return *this;
}

SigmaShares sigma_shares(const std::vector<TrackRow>& rows, const import::WalkScore& score,
                         const std::vector<import::Landmark>& landmarks) {
  SigmaShares out;
  if (rows.empty()) return out;
  for (const import::LandmarkError& e : score.errors) {
    const auto mark = std::find_if(landmarks.begin(), landmarks.end(),
                                   [&](const import::Landmark& m) { return m.counter == e.counter && m.t_s == e.t_s; });
    if (mark == landmarks.end()) continue;
    auto it = std::lower_bound(rows.begin(), rows.end(), e.t_s, [](const TrackRow& r, double t) { return r.t_s < t; });
    if (it == rows.end() || (it != rows.begin() && e.t_s - (it - 1)->t_s < it->t_s - e.t_s)) --it;
    const double det = it->cov_ee_m2 * it->cov_nn_m2 - it->cov_en_m2 * it->cov_en_m2;
    if (!(det > 0.0)) continue;
    // The landmark's position from the scored error: the estimate's local offset from it.
    const import::LocalPlane plane(e.est_lat_deg, e.est_lon_deg);
    double de = 0.0, dn = 0.0;
    plane.to_local(mark->lat_deg, mark->lon_deg, de, dn);
    const double d2 = (it->cov_nn_m2 * de * de - 2.0 * it->cov_en_m2 * de * dn + it->cov_ee_m2 * dn * dn) / det;
    ++out.landmarks;
    if (d2 <= 1.0) ++out.within_1sigma;
    if (d2 <= 4.0) ++out.within_2sigma;
  }
  return out;
}

namespace {

/// Dense ground truth: linear interpolation between landmarks in a local plane.
class GroundTruth {
 public:
  GroundTruth(const std::vector<import::Landmark>& marks, const import::LocalPlane& plane) {
    for (const import::Landmark& m : marks) {
      Point p{m.t_s, 0.0, 0.0};
      plane.to_local(m.lat_deg, m.lon_deg, p.east_m, p.north_m);
      points_.push_back(p);
    }
    std::stable_sort(points_.begin(), points_.end(), [](const Point& a, const Point& b) { return a.t_s < b.t_s; });
  }
  /// Position at t, or false outside the landmarks' time span.
  bool at(double t_s, double& east_m, double& north_m) const {
    if (points_.size() < 2 || t_s < points_.front().t_s || t_s > points_.back().t_s) return false;
    auto it = std::upper_bound(points_.begin(), points_.end(), t_s, [](double t, const Point& p) { return t < p.t_s; });
    if (it == points_.end()) it = points_.end() - 1;
    const Point& b = *it;
    const Point& a = *(it - 1);
    const double w = b.t_s > a.t_s ? (t_s - a.t_s) / (b.t_s - a.t_s) : 0.0;
    east_m = a.east_m + w * (b.east_m - a.east_m);
    north_m = a.north_m + w * (b.north_m - a.north_m);
    return true;
  }

 private:
  struct Point {
    double t_s, east_m, north_m;
  };
  std::vector<Point> points_;
};

double to_deg(double rad) { return rad / engine::kRadPerDeg; }

/// The log fix behind each epoch's fix: the log's fixes by AppTimestamp, walked once.
class FixMatcher {
 public:
  explicit FixMatcher(const std::vector<import::GnssSample>& gnss) : gnss_(gnss), order_(gnss.size()) {
    for (std::size_t i = 0; i < order_.size(); ++i) order_[i] = i;
    std::stable_sort(order_.begin(), order_.end(),
                     [&](std::size_t a, std::size_t b) { return gnss_[a].app_t_s < gnss_[b].app_t_s; });
  }
  /// The latest log fix in (t_prev_s, epoch.t_s] at the epoch's fix position, if any.
  std::optional<std::size_t> next(const engine::Epoch& epoch, double t_prev_s) {
    std::optional<std::size_t> fix_index;
    while (cursor_ < order_.size() && gnss_[order_[cursor_]].app_t_s <= epoch.t_s) {
      const import::GnssSample& g = gnss_[order_[cursor_]];
      if (!epoch.gnss.empty() && g.app_t_s > t_prev_s && g.lat_deg == epoch.gnss.front().lat_deg &&
          g.lon_deg == epoch.gnss.front().lon_deg)
        fix_index = order_[cursor_];
      ++cursor_;
    }
    return fix_index;
  }

 private:
  const std::vector<import::GnssSample>& gnss_;
  std::vector<std::size_t> order_;
  std::size_t cursor_ = 0;
};

/// The filter's state after an epoch, against the ground truth (the trace row's filter columns).
void trace_filter_state(const engine::Session& session, const engine::Epoch& epoch, const GroundTruth& truth,
                        TraceRow& tr) {
  const engine::StateLayout& L = session.layout();
  const engine::StateVector& x = session.filter().x();
  const engine::StateMatrix& P = session.filter().P();
  tr.east_m = x(L.y);
  tr.north_m = x(L.x);
  tr.sigma_m = std::sqrt(P(L.y, L.y) + P(L.x, L.x));
  tr.speed_mps = engine::walked_speed_mps(x, L);
  tr.speed_sigma_mps = engine::walked_speed_sigma_mps(x, P, L);
  tr.heading_deg = to_deg(engine::wrap_angle_rad(x(L.alpha)));
  tr.heading_sigma_deg = to_deg(std::sqrt(P(L.alpha, L.alpha)));
  tr.step_scale = x(L.scale);
  for (int c = 0; c < 2; ++c) tr.offset_deg[c] = to_deg(x(L.offset[c]));
  if (L.rate_bias >= 0) tr.rate_bias_dps = to_deg(x(L.rate_bias));
  tr.bias_e_m = x(L.bias_e[0]);
  tr.bias_n_m = x(L.bias_n[0]);
  tr.bias_sigma_m = std::sqrt(P(L.bias_e[0], L.bias_e[0]));
  if (!session.history().empty() && session.history().back().t_s == epoch.t_s)
    tr.bias_sigma_pred_m = std::sqrt(session.history().back().P_pred(L.bias_e[0], L.bias_e[0]));
  double te = 0, tn = 0;
  if (truth.at(epoch.t_s, te, tn)) tr.est_error_m = std::hypot(tr.east_m - te, tr.north_m - tn);
  if (epoch.gnss.empty() || !session.frame()) return;
  const engine::LocalPoint p = session.frame()->to_local(epoch.gnss.front().lat_deg, epoch.gnss.front().lon_deg);
  tr.gnss_accuracy_m = epoch.gnss.front().accuracy_m.value_or(0.0);
  const auto& hist = session.history();
  if (!hist.empty() && hist.back().t_s == epoch.t_s) {
    const engine::StateVector& xp = hist.back().x_pred;
    tr.gnss_innovation_e_m = p.y_east_m - (xp(L.y) + xp(L.bias_e[0]));
    tr.gnss_innovation_n_m = p.x_north_m - (xp(L.x) + xp(L.bias_n[0]));
  }
  if (truth.at(epoch.t_s, te, tn)) tr.gnss_error_m = std::hypot(p.y_east_m - te, p.x_north_m - tn);
}

/// One epoch's trace row; counts the fixes offered and used, and marks the log fix the filter did
/// not use.
TraceRow trace_row(const engine::Session& session, const engine::Epoch& epoch, const engine::Estimate& est,
                   const GroundTruth& truth, std::optional<std::size_t> fix_index,
                   std::optional<std::int64_t>& previous_count, LogEvalResult& res) {
  TraceRow tr;
  tr.t_s = epoch.t_s;
  tr.mode = engine::to_string(est.mode);
  tr.standstill = est.situation.standstill;
  for (const engine::CompassReading& c : epoch.compass)
    if (c.sensor >= 0 && c.sensor < 2) tr.compass_deg[c.sensor] = to_deg(c.azimuth_rad);
  if (epoch.steps) {
    if (previous_count) tr.steps_in_epoch = epoch.steps->count - *previous_count;
    tr.step_length_m = epoch.steps->step_length_m;
    previous_count = epoch.steps->count;
  }
  for (const engine::ReadingOutcome& r : est.readings) {
    if (r.reading == "steps") tr.steps_status = r.update ? engine::to_string(*r.update) : engine::to_string(r.verdict);
    if (r.reading != "gnss[0]") continue;
    ++res.fixes_offered;
    if (r.used) ++res.fixes_used;
    tr.gnss_status = r.update ? engine::to_string(*r.update) : engine::to_string(r.verdict);
    if (fix_index && !r.used) res.gnss_rejected[*fix_index] = true;
  }
  if (session.filter().initialised()) trace_filter_state(session, epoch, truth, tr);
  return tr;
}

/// The landmark interval [landmarks[i].t_s, landmarks[i + 1].t_s) that holds t_s, if any (the
/// landmarks in time order).
std::optional<std::size_t> landmark_interval(const std::vector<import::Landmark>& landmarks, double t_s) {
  for (std::size_t i = 0; i + 1 < landmarks.size(); ++i)
    if (t_s >= landmarks[i].t_s && t_s < landmarks[i + 1].t_s) return i;
  return std::nullopt;
}

/// Counts the epoch's situation; `vertical_seen` marks the landmark intervals with a stairs or
/// lift epoch.
void count_situation(const engine::Estimate& est, const std::vector<import::Landmark>& landmarks,
                     std::vector<bool>& vertical_seen, SituationCounts& c) {
  if (est.situation.vertical != engine::Vertical::level) {
    if (est.situation.vertical == engine::Vertical::stairs)
      ++c.stairs;
    else
      ++c.lift;
    if (const std::optional<std::size_t> i = landmark_interval(landmarks, est.t_s)) {
      vertical_seen[*i] = true;
      if (landmarks[*i].floor != landmarks[*i + 1].floor) ++c.vertical_between_floors;
    }
  }
  ++c.epochs;
  if (est.situation.standstill) ++c.standstill;
  if (est.situation.gnss_class == engine::GnssClass::none) ++c.gnss_none;
  if (est.situation.gnss_class == engine::GnssClass::little) ++c.gnss_little;
  if (est.situation.magnetic_disturbance) ++c.magnetic;
  if (est.situation.gait == engine::Gait::running) ++c.running;
}

/// The live and smoothed rows from the first landmark to the last (one epoch beyond it, so that it
/// is interpolated).
void track_rows(const engine::Session& session, const std::vector<engine::Estimate>& estimates,
                const std::vector<int>& row_floor, double last_landmark_t_s, LogEvalResult& res) {
  const engine::SmoothedTrack track = engine::smoothed_estimates(session, estimates);
  for (std::size_t k = 0; k < estimates.size(); ++k) {
    const engine::Estimate& est = estimates[k];
    if (!est.valid) continue;
    TrackRow live{est.t_s,       est.lat_deg,   est.lon_deg,  row_floor[k], est.sigma_m, engine::to_string(est.mode),
                  est.cov_yy_m2, est.cov_yx_m2, est.cov_xx_m2};
    TrackRow sm = live;
    if (track.smoothed[k]) {
      const engine::Estimate& s = track.estimates[k];
      sm.lat_deg = s.lat_deg;
      sm.lon_deg = s.lon_deg;
      sm.sigma_m = s.sigma_m;
      sm.cov_ee_m2 = s.cov_yy_m2;
      sm.cov_en_m2 = s.cov_yx_m2;
      sm.cov_nn_m2 = s.cov_xx_m2;
    }
    res.live.push_back(live);
    res.smoothed.push_back(sm);
    if (est.t_s >= last_landmark_t_s) break;
  }
}

/// The log read and adapted to epochs; nullopt with error when it cannot be evaluated.
std::optional<import::SensorLog> read_log(const std::filesystem::path& log_path, const LogEvalOptions& options,
                                          std::string& error) {
  std::string read_error;
  std::optional<import::SensorLog> log = import::load_getsensordata(log_path, {}, &read_error);
  if (!log) {
    error = log_path.string() + ": cannot read the log" + (read_error.empty() ? "" : " (" + read_error + ")");
    return std::nullopt;
  }
  if (log->landmarks.empty()) {
    error = log_path.string() + ": no ground-truth landmarks (POSI lines); the start anchor and the score need them";
    return std::nullopt;
  }
  if (!(options.epoch_rate_hz >= 2.0 && options.epoch_rate_hz <= 100.0)) {
    error = "the epoch rate must be 2..100 Hz";
    return std::nullopt;
  }
  return log;
}

}  // namespace

std::optional<LogEvalResult> evaluate_log(const std::filesystem::path& log_path, const engine::Prefilter& prefilter,
                                          const LogEvalOptions& options, std::string& error) {
  std::optional<import::SensorLog> log = read_log(log_path, options, error);
  if (!log) return std::nullopt;
  import::AdapterOptions adapter;
  adapter.epoch_rate_hz = options.epoch_rate_hz;
  adapter.drop_no_satellite_fixes = options.drop_no_satellite_fixes;
  const import::AdaptedLog adapted = import::adapt_phone_log(*log, adapter);
  if (!adapted.start_anchor || adapted.epochs.empty()) {
    error = log_path.string() + ": no epochs from the first landmark on";
    return std::nullopt;
  }

  LogEvalResult res;
  res.name = log_name(log_path);
  res.phone = log->phone;
  res.landmarks = log->landmarks;
  res.gnss = log->gnss;
  res.gnss_rejected.assign(log->gnss.size(), false);
  res.epochs = adapted.epochs.size();

  const import::Landmark& start = *adapted.start_landmark;
  const import::LocalPlane plane(start.lat_deg, start.lon_deg);
  const GroundTruth truth(log->landmarks, plane);
  double last_landmark_t_s = start.t_s;
  for (const import::Landmark& m : log->landmarks) last_landmark_t_s = std::max(last_landmark_t_s, m.t_s);

  engine::SessionOptions so = engine::session_options_for(options.profile, options.motion_model);
  so.origin = engine::GeoPoint{start.lat_deg, start.lon_deg, 0.0};
  so.keep_history = true;
  engine::Session session(so, prefilter);
  FixMatcher fixes(log->gnss);

  std::vector<import::Landmark> landmarks_by_time = log->landmarks;
  std::stable_sort(landmarks_by_time.begin(), landmarks_by_time.end(),
                   [](const import::Landmark& a, const import::Landmark& b) { return a.t_s < b.t_s; });
  std::vector<bool> vertical_seen(landmarks_by_time.size(), false);
  std::vector<engine::Estimate> estimates;
  estimates.reserve(adapted.epochs.size());
  std::vector<int> row_floor;
  std::optional<std::int64_t> previous_count;
  double t_prev = -1e300;
  for (const engine::Epoch& epoch : adapted.epochs) {
    const engine::Estimate est = session.process(epoch);
    // The session's own floor (its tracker over the prefilter's pressure decisions), else the start floor.
    if (std::find(est.flags.begin(), est.flags.end(), "FLOOR_CHANGE") != est.flags.end()) ++res.floor_transitions;
    row_floor.push_back(est.floor ? *est.floor : start.floor);
    const std::optional<std::size_t> fix_index = fixes.next(epoch, t_prev);
    res.trace.push_back(trace_row(session, epoch, est, truth, fix_index, previous_count, res));
    count_situation(est, landmarks_by_time, vertical_seen, res.situations);
    estimates.push_back(est);
    t_prev = epoch.t_s;
  }
  res.resets = session.resets();
  for (std::size_t i = 0; i + 1 < landmarks_by_time.size(); ++i) {
    if (landmarks_by_time[i].floor == landmarks_by_time[i + 1].floor) continue;
    ++res.situations.floor_changes;
    if (vertical_seen[i]) ++res.situations.floor_changes_seen;
  }
  track_rows(session, estimates, row_floor, last_landmark_t_s, res);

  res.gnss_baseline = import::raw_gnss_baseline(*log);
  res.pdr_baseline = import::pdr_baseline(*log, adapted);
  res.live_score = import::score_walk(res.name, to_estimate_rows(res.live), log->landmarks);
  res.smoothed_score = import::score_walk(res.name, to_estimate_rows(res.smoothed), log->landmarks);
  res.gnss_score = import::score_walk(res.name, res.gnss_baseline, log->landmarks);
  res.pdr_score = import::score_walk(res.name, res.pdr_baseline, log->landmarks);
  res.live_shares = sigma_shares(res.live, res.live_score, log->landmarks);
  res.smoothed_shares = sigma_shares(res.smoothed, res.smoothed_score, log->landmarks);
  return res;
}

bool write_track_csv(const std::filesystem::path& path, const std::vector<TrackRow>& rows, std::string& error) {
  std::FILE* f = std::fopen(path.string().c_str(), "w");
  if (!f) {
    error = "cannot write " + path.string();
    return false;
  }
  std::fputs("t,lat,lon,floor,sigma_m,mode\n", f);
  for (const TrackRow& r : rows)
    std::fprintf(f, "%.3f,%.9f,%.9f,%d,%.3f,%s\n", r.t_s, r.lat_deg, r.lon_deg, r.floor, r.sigma_m, r.mode.c_str());
  const bool ok = std::fclose(f) == 0;
  if (!ok) error = "cannot write " + path.string();
  return ok;
}

bool write_trace_csv(const std::filesystem::path& path, const std::vector<TraceRow>& rows, std::string& error) {
  std::FILE* f = std::fopen(path.string().c_str(), "w");
  if (!f) {
    error = "cannot write " + path.string();
    return false;
  }
  std::fputs(
      "t,east_m,north_m,sigma_m,v_mps,v_sigma_mps,heading_deg,heading_sigma_deg,step_scale,offset0_deg,"
      "offset1_deg,rate_bias_dps,bias_e_m,bias_n_m,bias_sigma_pred_m,bias_sigma_m,compass0_deg,compass1_deg,steps,step_"
      "length_m,"
      "standstill,steps_status,"
      "gnss_status,gnss_accuracy_m,gnss_innov_e_m,gnss_innov_n_m,gnss_error_m,est_error_m,mode\n",
      f);
  auto opt = [](const std::optional<double>& v) {
    char b[32] = "";
    if (v) std::snprintf(b, sizeof b, "%.2f", *v);
    return std::string(b);
  };
  for (const TraceRow& r : rows) {
    std::fprintf(
        f,
        "%.3f,%.2f,%.2f,%.2f,%.3f,%.3f,%.1f,%.1f,%.3f,%.1f,%.1f,%.3f,%.2f,%.2f,%.2f,%.2f,%s,%s,%lld,%s,%d,%s,%s,%."
        "1f,%.2f,%.2f,"
        "%.2f,%.2f,%s\n",
        r.t_s, r.east_m, r.north_m, r.sigma_m, r.speed_mps, r.speed_sigma_mps, r.heading_deg, r.heading_sigma_deg,
        r.step_scale, r.offset_deg[0], r.offset_deg[1], r.rate_bias_dps, r.bias_e_m, r.bias_n_m, r.bias_sigma_pred_m,
        r.bias_sigma_m, opt(r.compass_deg[0]).c_str(), opt(r.compass_deg[1]).c_str(), r.steps_in_epoch,
        opt(r.step_length_m).c_str(), r.standstill ? 1 : 0, r.steps_status.c_str(), r.gnss_status.c_str(),
        r.gnss_accuracy_m, r.gnss_innovation_e_m, r.gnss_innovation_n_m, r.gnss_error_m, r.est_error_m, r.mode.c_str());
  }
  const bool ok = std::fclose(f) == 0;
  if (!ok) error = "cannot write " + path.string();
  return ok;
}

}  // namespace wikaf::app
