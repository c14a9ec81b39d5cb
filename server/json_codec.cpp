#include "server/json_codec.hpp"

#include <charconv>
#include <cmath>
#include <string_view>
#include <nlohmann/json.hpp>
#include <sstream>

#include "engine/units.hpp"

namespace wikaf::app {

using nlohmann::json;
using nlohmann::ordered_json;
namespace eng = wikaf::engine;

namespace {

// ---- validation helpers ------------------------------------------------------------------------

struct Checker {
  std::optional<DecodeError> error;

  bool fail(const std::string& field, const std::string& message, bool range = false) {
    if (!error) error = DecodeError{field, message, range};
    return false;
  }

  template <class J>
  bool number(const J& obj, const char* key, const std::string& path, double& out, bool required, double lo, double hi) {
    auto it = obj.find(key);
    if (it == obj.end() || it->is_null()) {
      if (required) return fail(path + key, "is required");
      return false;
    }
    if (!it->is_number()) return fail(path + key, "must be a number");
    const double v = it->template get<double>();
    if (!std::isfinite(v)) return fail(path + key, "must be finite", true);
    if (v < lo || v > hi) {
      std::ostringstream m;
      m << "must be within [" << lo << ", " << hi << "]";
      return fail(path + key, m.str(), true);
    }
    out = v;
    return true;
  }

  template <class J>
  bool integer(const J& obj, const char* key, const std::string& path, long long& out, bool required, long long lo,
               long long hi) {
    auto it = obj.find(key);
    if (it == obj.end() || it->is_null()) {
      if (required) return fail(path + key, "is required");
      return false;
    }
    if (!it->is_number_integer()) return fail(path + key, "must be an integer");
    const long long v = it->template get<long long>();
    if (v < lo || v > hi) return fail(path + key, "must be within [" + std::to_string(lo) + ", " + std::to_string(hi) + "]", true);
    out = v;
    return true;
  }

  template <class J>
  std::optional<double> opt_number(const J& obj, const char* key, const std::string& path, double lo, double hi) {
    double v;
    if (number(obj, key, path, v, false, lo, hi)) return v;
    return std::nullopt;
  }
};

constexpr long long kMaxSteps = 1000000000000LL;

bool decode_epoch_json(const json& j, eng::Epoch& e, Checker& c, const std::string& at) {
  if (!j.is_object()) return c.fail(at, "an epoch must be a JSON object");
  static const char* known[] = {"t_s", "seq", "gnss", "compass", "pressure", "steps", "anchor"};
  for (auto it = j.begin(); it != j.end(); ++it) {
    bool ok = false;
    for (const char* k : known) ok = ok || it.key() == k;
    if (!ok) return c.fail(at + it.key(), "unknown field");
  }
  e = eng::Epoch{};
  if (!c.number(j, "t_s", at, e.t_s, true, -1e12, 1e12)) return false;
  long long seq;
  if (c.integer(j, "seq", at, seq, false, 0, (1LL << 53))) e.seq = seq;
  if (c.error) return false;

  auto array_of = [&](const char* key) -> const json* {
    auto it = j.find(key);
    if (it == j.end() || it->is_null()) return nullptr;
    if (!it->is_array()) {
      c.fail(at + key, "must be an array");
      return nullptr;
    }
    if (it->size() > static_cast<size_t>(eng::kSensorSlots)) {
      c.fail(at + key, "at most " + std::to_string(eng::kSensorSlots) + " readings (one per sensor slot)", true);
      return nullptr;
    }
    return &*it;
  };
  auto slot = [&](const json& o, const char* key, const std::string& path, bool used[eng::kSensorSlots]) -> int {
    long long s = 0;
    if (!c.integer(o, key, path, s, false, 0, eng::kSensorSlots - 1) && c.error) return -1;
    if (used[s]) {
      c.fail(path + key, "two readings for the same sensor slot", true);
      return -1;
    }
    used[s] = true;
    return static_cast<int>(s);
  };

  if (const json* a = array_of("gnss")) {
    bool used[eng::kSensorSlots] = {};
    for (size_t i = 0; i < a->size(); ++i) {
      const json& o = (*a)[i];
      const std::string p = at + "gnss[" + std::to_string(i) + "].";
      if (!o.is_object()) return c.fail(p.substr(0, p.size() - 1), "must be an object");
      eng::GnssFix f;
      if ((f.receiver = slot(o, "receiver", p, used)) < 0) return false;
      if (!c.number(o, "lat_deg", p, f.lat_deg, true, -90, 90)) return false;
      if (!c.number(o, "lon_deg", p, f.lon_deg, true, -180, 180)) return false;
      f.height_m = c.opt_number(o, "height_m", p, -1000, 100000);
      f.accuracy_m = c.opt_number(o, "accuracy_m", p, 0, 1e6);
      double d;
      long long n;
      if (c.integer(o, "satellites", p, n, false, 0, 1000)) f.satellites = static_cast<int>(n);
      f.hdop = c.opt_number(o, "hdop", p, 0, 1000);
      f.speed_mps = c.opt_number(o, "speed_mps", p, 0, 1000);
      if (c.number(o, "course_deg", p, d, false, -360, 360)) f.course_rad = eng::deg_to_rad(d);
      if (c.error) return false;
      e.gnss.push_back(f);
    }
  }
  if (c.error) return false;
  if (const json* a = array_of("compass")) {
    bool used[eng::kSensorSlots] = {};
    for (size_t i = 0; i < a->size(); ++i) {
      const json& o = (*a)[i];
      const std::string p = at + "compass[" + std::to_string(i) + "].";
      if (!o.is_object()) return c.fail(p.substr(0, p.size() - 1), "must be an object");
      eng::CompassReading r;
      if ((r.sensor = slot(o, "sensor", p, used)) < 0) return false;
      double v;
      const bool has_deg = o.contains("azimuth_deg"), has_gon = o.contains("azimuth_gon");
      if (has_deg == has_gon) return c.fail(p + "azimuth_deg", "give exactly one of azimuth_deg and azimuth_gon");
      if (has_deg) {
        if (!c.number(o, "azimuth_deg", p, v, true, -360, 360)) return false;
        r.azimuth_rad = eng::wrap_angle_rad(eng::deg_to_rad(v));
      } else {
        if (!c.number(o, "azimuth_gon", p, v, true, -400, 400)) return false;
        r.azimuth_rad = eng::wrap_angle_rad(eng::gon_to_rad(v));
      }
      r.field_ut = c.opt_number(o, "field_ut", p, 0, 10000);
      if (c.error) return false;
      e.compass.push_back(r);
    }
  }
  if (c.error) return false;
  if (const json* a = array_of("pressure")) {
    bool used[eng::kSensorSlots] = {};
    for (size_t i = 0; i < a->size(); ++i) {
      const json& o = (*a)[i];
      const std::string p = at + "pressure[" + std::to_string(i) + "].";
      if (!o.is_object()) return c.fail(p.substr(0, p.size() - 1), "must be an object");
      eng::PressureReading r;
      if ((r.sensor = slot(o, "sensor", p, used)) < 0) return false;
      if (!c.number(o, "pressure_hpa", p, r.pressure_hpa, true, 100, 1200)) return false;
      r.temperature_c = c.opt_number(o, "temperature_c", p, -90, 70);
      if (c.error) return false;
      e.pressure.push_back(r);
    }
  }
  if (c.error) return false;
  if (auto it = j.find("steps"); it != j.end() && !it->is_null()) {
    const std::string p = at + "steps.";
    if (!it->is_object()) return c.fail(at + "steps", "must be an object");
    eng::StepReading s;
    long long n;
    if (!c.integer(*it, "count", p, n, true, 0, kMaxSteps)) return false;
    s.count = n;
    s.step_length_m = c.opt_number(*it, "step_length_m", p, 0.05, 3.0);
    if (c.error) return false;
    e.steps = s;
  }
  if (auto it = j.find("anchor"); it != j.end() && !it->is_null()) {
    const std::string p = at + "anchor.";
    if (!it->is_object()) return c.fail(at + "anchor", "must be an object");
    eng::Anchor a;
    if (!c.number(*it, "lat_deg", p, a.lat_deg, true, -90, 90)) return false;
    if (!c.number(*it, "lon_deg", p, a.lon_deg, true, -180, 180)) return false;
    long long f;
    if (c.integer(*it, "floor", p, f, false, -200, 300)) a.floor = static_cast<int>(f);
    double s;
    if (c.number(*it, "sigma_m", p, s, false, 0.01, 1e5)) a.sigma_m = s;
    if (c.error) return false;
    e.anchor = a;
  }
  return !c.error;
}

eng::GnssClass class_from_name(const std::string& s, bool& ok) {
  ok = true;
  if (s == "very_good") return eng::GnssClass::very_good;
  if (s == "good") return eng::GnssClass::good;
  if (s == "little") return eng::GnssClass::little;
  if (s == "none") return eng::GnssClass::none;
  ok = false;
  return eng::GnssClass::none;
}

}  // namespace

std::optional<DecodeError> decode_epoch(const std::string& text, eng::Epoch& out) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded()) return DecodeError{"", "not valid JSON", false};
  Checker c;
  decode_epoch_json(j, out, c, "");
  return c.error;
}

namespace {

/// The elements of a JSON array's text (already parsed, so valid), each as its own text with the
/// whitespace outside strings removed: numbers and strings stay as the client wrote them.
bool split_array_elements(const std::string& s, std::size_t open_bracket, std::vector<std::string>& out) {
  std::string cur;
  int depth = 0;
  bool in_string = false;
  for (std::size_t i = open_bracket + 1; i < s.size(); ++i) {
    const char c = s[i];
    if (in_string) {
      cur.push_back(c);
      if (c == '\\' && i + 1 < s.size()) cur.push_back(s[++i]);
      else if (c == '"') in_string = false;
      continue;
    }
    switch (c) {
      case ' ': case '\t': case '\r': case '\n': continue;
      case '"': {  // a key: copied up to its closing quote at once
        const std::size_t end = s.find_first_of("\"\\", i + 1);
        if (end == std::string::npos) return false;
        cur.append(s, i, end - i);
        i = end - 1;
        in_string = true;
        continue;
      }
      case '{': case '[': ++depth; break;
      case '}': case ']':
        if (depth == 0) {
          if (!cur.empty()) out.push_back(std::move(cur));
          return true;
        }
        --depth;
        break;
      case ',':
        if (depth == 0) {
          out.push_back(std::move(cur));
          cur.clear();
          continue;
        }
        break;
      default: break;
    }
    cur.push_back(c);
  }
  return false;
}

}  // namespace

namespace {

std::optional<DecodeError> decode_epochs_into(const std::string& text, std::vector<eng::Epoch>& out,
                                              std::vector<std::string>* texts);

}  // namespace

std::optional<DecodeError> decode_epochs(const std::string& text, std::vector<eng::Epoch>& out,
                                         std::vector<std::string>* texts) {
  // On an error nothing is left behind in out or texts that a caller might store.
  const std::size_t out_size = out.size(), texts_size = texts ? texts->size() : 0;
  std::optional<DecodeError> error = decode_epochs_into(text, out, texts);
  if (error) {
    out.resize(out_size);
    if (texts) texts->resize(texts_size);
  }
  return error;
}

namespace {

std::optional<DecodeError> decode_epochs_into(const std::string& text, std::vector<eng::Epoch>& out,
                                              std::vector<std::string>* texts) {
  size_t first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return DecodeError{"", "no epochs", false};
  Checker c;
  if (text[first] == '[') {
    const json j = json::parse(text, nullptr, false);
    if (j.is_discarded()) return DecodeError{"", "not valid JSON", false};
    if (j.empty()) return DecodeError{"", "no epochs (an empty batch)", false};
    for (size_t i = 0; i < j.size(); ++i) {
      eng::Epoch e;
      if (!decode_epoch_json(j[i], e, c, "[" + std::to_string(i) + "].")) return c.error;
      out.push_back(std::move(e));
    }
    if (texts && (!split_array_elements(text, first, *texts) || texts->size() != j.size()))
      return DecodeError{"", "the batch could not be split into epochs", false};
    return std::nullopt;
  }
  // JSON lines (a single object is one line).
  std::istringstream in(text);
  std::string line;
  size_t lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const json j = json::parse(line, nullptr, false);
    const std::string at = "line " + std::to_string(lineno) + ": ";
    if (j.is_discarded()) return DecodeError{"line " + std::to_string(lineno), "not valid JSON", false};
    eng::Epoch e;
    const json& obj = j.is_object() && j.contains("epoch") && j.contains("truth") ? j["epoch"] : j;
    if (!decode_epoch_json(obj, e, c, at)) return c.error;
    out.push_back(std::move(e));
    if (texts) {
      if (!line.empty() && line.back() == '\r') line.pop_back();
      texts->push_back(line);
    }
  }
  return std::nullopt;
}

}  // namespace

bool decode_client_message(const std::string& text, ClientMessage& out) {
  out = ClientMessage{};
  const json j = json::parse(text, nullptr, false);
  if (!j.is_object()) return false;
  const auto string_member = [&](const char* name) -> std::string {
    auto it = j.find(name);
    return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
  };
  out.type = string_member("type");
  out.key = string_member("key");
  out.session_id = string_member("session_id");
  if (auto it = j.find("explain"); it != j.end()) out.explain = it->is_boolean() && it->get<bool>();
  const json* epoch = nullptr;
  if (out.type == "epoch") {
    auto it = j.find("epoch");
    if (it == j.end()) return true;
    epoch = &*it;
  } else if (out.type.empty()) {
    epoch = &j;
  } else {
    return true;
  }
  out.has_epoch = true;
  Checker c;
  // One epoch per message; an array of exactly one is taken as that epoch.
  const json& one = epoch->is_array() && epoch->size() == 1 ? epoch->front() : *epoch;
  if (epoch->is_array() && epoch->size() != 1) {
    out.epoch_error = DecodeError{"", "one epoch per message", false};
    return true;
  }
  eng::Epoch e;
  if (!decode_epoch_json(one, e, c, "")) {
    out.epoch_error = c.error;
    return true;
  }
  out.epochs.push_back(std::move(e));
  out.epoch_texts.push_back(one.dump());  // one line of compact JSON, as stored and replayed
  return true;
}

std::optional<DecodeError> decode_scenario(const std::string& text, eng::Scenario& s) {
  const ordered_json j = ordered_json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return DecodeError{"", "not a JSON object", false};
  Checker c;
  try {
    s = eng::Scenario{};
    s.name = j.value("name", "scenario");
    const auto& o = j.at("origin");
    s.origin = {o.at("lat_deg").get<double>(), o.at("lon_deg").get<double>(), o.value("height_m", 0.0)};
    const auto& w = j.at("walker");
    s.speed_mps = w.at("speed_mps").get<double>();
    s.step_length_m = w.value("step_length_m", 0.72);
    s.step_length_sd_m = w.value("step_length_sd_m", 0.04);
    s.cadence_hz = w.value("cadence_hz", s.speed_mps / s.step_length_m);
    s.start_y_east_m = j.at("start").at(0).get<double>();
    s.start_x_north_m = j.at("start").at(1).get<double>();
    for (const auto& leg : j.at("route")) {
      eng::ScenarioLeg l;
      l.section = leg.value("section", "");
      l.to_y_east_m = leg.at("to").at(0).get<double>();
      l.to_x_north_m = leg.at("to").at(1).get<double>();
      for (const auto& st : leg.at("gnss")) {
        bool ok;
        const eng::GnssClass cls = class_from_name(st.at("class").get<std::string>(), ok);
        if (!ok) return DecodeError{"route.gnss.class", "unknown GNSS class '" + st.at("class").get<std::string>() + "'"};
        l.gnss.push_back({st.at("until_m").get<double>(), cls});
      }
      s.route.push_back(std::move(l));
    }
    // Receivers, compasses, barometers: the first listed is slot 0 (instrument A), the second slot 1.
    const double default_white[2] = {0.3, 1.0};
    for (auto it = j.at("gnss_classes").begin(); it != j.at("gnss_classes").end(); ++it) {
      if (it.key() == "about") continue;
      bool ok;
      const eng::GnssClass cls = class_from_name(it.key(), ok);
      if (!ok) return DecodeError{"gnss_classes." + it.key(), "unknown GNSS class"};
      int r = 0;
      for (auto rv = it->begin(); rv != it->end() && r < eng::kSensorSlots; ++rv, ++r) {
        eng::GnssBehaviour& b = s.gnss[static_cast<int>(cls)][r];
        b.availability = rv->value("availability", 0.0);
        b.sigma_m = rv->value("sigma_m", 0.0);
        b.tau_s = rv->value("tau_s", 30.0);
        b.outlier_rate = rv->value("outlier_rate", 0.0);
        b.outlier_m = rv->value("outlier_m", 0.0);
        b.white_sigma_m = rv->value("white_sigma_m", default_white[r]);
      }
    }
    int cidx = 0;
    for (auto it = j.at("compasses").begin(); it != j.at("compasses").end(); ++it) {
      if (it.key() == "disturbances") {
        s.disturbance_rate_per_100m = it->value("rate_per_100m", 0.0);
        s.disturbance_bias_min_rad = eng::gon_to_rad(it->at("bias_gon").at(0).get<double>());
        s.disturbance_bias_max_rad = eng::gon_to_rad(it->at("bias_gon").at(1).get<double>());
        s.disturbance_duration_min_s = it->at("duration_s").at(0).get<double>();
        s.disturbance_duration_max_s = it->at("duration_s").at(1).get<double>();
        continue;
      }
      if (cidx >= eng::kSensorSlots) continue;
      s.compass[cidx].sigma_rad = eng::gon_to_rad(it->value("sigma_gon", 0.0));
      s.compass[cidx].lag_s = it->value("lag_s", 0.0);
      s.compass[cidx].mounting_offset_rad = eng::gon_to_rad(it->value("mounting_offset_gon", 0.0));
      ++cidx;
    }
    int bidx = 0;
    for (auto it = j.at("barometers").begin(); it != j.at("barometers").end(); ++it) {
      if (it.key() == "weather_drift_hpa_per_h") {
        s.weather_drift_hpa_per_h = it->get<double>();
        continue;
      }
      if (!it->is_object() || bidx >= eng::kSensorSlots) continue;
      s.barometer_sigma_m[bidx++] = it->value("sigma_m", 0.3);
    }
    if (j.contains("steps")) {
      s.step_miss_rate = j["steps"].value("miss_rate", 0.0);
      s.step_extra_rate = j["steps"].value("extra_rate", 0.0);
    }
    s.epoch_rate_hz = j.value("epoch_rate_hz", 1.0);
    for (const auto& r : j.value("report_sections", ordered_json::array())) {
      s.sections.push_back({r.value("name", ""), r.value("from_m", 0.0), r.value("to_m", 0.0), r.value("paper_gnss", ""),
                            r.value("paper_rms_m", 0.0)});
    }
  } catch (const std::exception& ex) {
    return DecodeError{"", std::string("scenario: ") + ex.what(), false};
  }
  if (s.route.empty()) return DecodeError{"route", "is empty"};
  if (!(s.speed_mps > 0)) return DecodeError{"walker.speed_mps", "must be positive", true};
  if (!(s.epoch_rate_hz > 0)) return DecodeError{"epoch_rate_hz", "must be positive", true};
  return c.error;
}

std::string encode_epoch(const eng::Epoch& e) {
  json j;
  j["t_s"] = e.t_s;
  if (e.seq >= 0) j["seq"] = e.seq;
  if (!e.gnss.empty()) {
    json a = json::array();
    for (const eng::GnssFix& f : e.gnss) {
      json o = {{"receiver", f.receiver}, {"lat_deg", f.lat_deg}, {"lon_deg", f.lon_deg}};
      if (f.height_m) o["height_m"] = *f.height_m;
      if (f.accuracy_m) o["accuracy_m"] = *f.accuracy_m;
      if (f.satellites) o["satellites"] = *f.satellites;
      if (f.hdop) o["hdop"] = *f.hdop;
      if (f.speed_mps) o["speed_mps"] = *f.speed_mps;
      if (f.course_rad) o["course_deg"] = eng::rad_to_deg(*f.course_rad);
      a.push_back(o);
    }
    j["gnss"] = a;
  }
  if (!e.compass.empty()) {
    json a = json::array();
    for (const eng::CompassReading& c : e.compass) {
      json o = {{"sensor", c.sensor}, {"azimuth_deg", eng::rad_to_deg(c.azimuth_rad)}};
      if (c.field_ut) o["field_ut"] = *c.field_ut;
      a.push_back(o);
    }
    j["compass"] = a;
  }
  if (!e.pressure.empty()) {
    json a = json::array();
    for (const eng::PressureReading& p : e.pressure) {
      json o = {{"sensor", p.sensor}, {"pressure_hpa", p.pressure_hpa}};
      if (p.temperature_c) o["temperature_c"] = *p.temperature_c;
      a.push_back(o);
    }
    j["pressure"] = a;
  }
  if (e.steps) {
    j["steps"] = {{"count", e.steps->count}};
    if (e.steps->step_length_m) j["steps"]["step_length_m"] = *e.steps->step_length_m;
  }
  if (e.anchor) {
    j["anchor"] = {{"lat_deg", e.anchor->lat_deg}, {"lon_deg", e.anchor->lon_deg}, {"sigma_m", e.anchor->sigma_m}};
    if (e.anchor->floor) j["anchor"]["floor"] = *e.anchor->floor;
  }
  return j.dump();
}

std::string encode_truth(const eng::SimTruth& t) {
  json j = {{"t_s", t.t_s},
            {"y_east_m", t.y_east_m},
            {"x_north_m", t.x_north_m},
            {"heading_deg", eng::rad_to_deg(t.heading_rad)},
            {"distance_m", t.distance_m},
            {"height_m", t.height_m},
            {"leg", t.leg},
            {"gnss_class", eng::to_string(t.gnss_class)},
            {"gnss_outlier_m", {t.gnss_outlier_m[0], t.gnss_outlier_m[1]}},
            {"compass_disturbance_gon",
             {eng::rad_to_gon(t.compass_disturbance_rad[0]), eng::rad_to_gon(t.compass_disturbance_rad[1])}}};
  return j.dump();
}

namespace {

/// A compact JSON text written member by member: the estimate is written on every epoch, and
/// building a document first (a std::map per object) cost more than the filter itself.
class JsonWriter {
 public:
  explicit JsonWriter(std::string& out) : out_(out) {}
  JsonWriter& open_object() { return value_start(), out_.push_back('{'), first_ = true, *this; }
  JsonWriter& close_object() { return out_.push_back('}'), first_ = false, *this; }
  JsonWriter& open_array() { return value_start(), out_.push_back('['), first_ = true, *this; }
  JsonWriter& close_array() { return out_.push_back(']'), first_ = false, *this; }
  JsonWriter& key(std::string_view k) {
    if (!first_) out_.push_back(',');
    string_body(k);
    out_.push_back(':');
    after_key_ = true;
    return *this;
  }
  JsonWriter& value(std::string_view v) { return value_start(), string_body(v), *this; }
  JsonWriter& value(const char* v) { return value(std::string_view(v)); }
  JsonWriter& value(bool v) { return value_start(), out_ += v ? "true" : "false", *this; }
  JsonWriter& value(std::int64_t v) { return value_start(), out_ += std::to_string(v), *this; }
  JsonWriter& value(int v) { return value(static_cast<std::int64_t>(v)); }
  /// Shortest text that reads back to the same double; NaN and infinities as null (as JSON has none).
  JsonWriter& value(double v) {
    value_start();
    if (!std::isfinite(v)) return out_ += "null", *this;
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    out_.append(buf, r.ptr);
    return *this;
  }
  template <class T>
  JsonWriter& member(std::string_view k, const T& v) { return key(k).value(v); }

 private:
  void value_start() {
    if (!after_key_ && !first_) out_.push_back(',');
    after_key_ = false;
    first_ = false;
  }
  /// A quoted string: quote, backslash and control characters escaped, invalid UTF-8 replaced by U+FFFD.
  void string_body(std::string_view v) {
    out_.push_back('"');
    for (std::size_t i = 0; i < v.size();) {
      std::size_t plain = i;  // a run that needs no escaping is appended at once
      while (plain < v.size() && static_cast<unsigned char>(v[plain]) >= 0x20 &&
             static_cast<unsigned char>(v[plain]) < 0x80 && v[plain] != '"' && v[plain] != '\\')
        ++plain;
      if (plain > i) {
        out_.append(v.data() + i, plain - i);
        i = plain;
        continue;
      }
      const auto c = static_cast<unsigned char>(v[i]);
      if (c == '"' || c == '\\') {
        out_.push_back('\\');
        out_.push_back(static_cast<char>(c));
        ++i;
      } else if (c < 0x20) {
        static constexpr char kHex[] = "0123456789abcdef";
        switch (c) {
          case '\n': out_ += "\\n"; break;
          case '\t': out_ += "\\t"; break;
          case '\r': out_ += "\\r"; break;
          case '\b': out_ += "\\b"; break;
          case '\f': out_ += "\\f"; break;
          default: out_ += "\\u00", out_.push_back(kHex[c >> 4]), out_.push_back(kHex[c & 15]);
        }
        ++i;
      } else {
        const std::size_t n = utf8_sequence_length(v, i);
        if (n == 0) {
          out_ += "\xEF\xBF\xBD";
          ++i;
        } else {
          out_.append(v.data() + i, n);
          i += n;
        }
      }
    }
    out_.push_back('"');
  }
  /// Length of the well-formed UTF-8 sequence at v[i] (RFC 3629), 0 if it is not one.
  static std::size_t utf8_sequence_length(std::string_view v, std::size_t i) {
    const auto b = [&](std::size_t k) { return static_cast<unsigned char>(v[i + k]); };
    const auto cont = [&](std::size_t k) { return i + k < v.size() && (b(k) & 0xC0) == 0x80; };
    const unsigned char c = b(0);
    if (c >= 0xC2 && c <= 0xDF) return cont(1) ? 2 : 0;
    if (c >= 0xE0 && c <= 0xEF) {
      if (!cont(1) || !cont(2)) return 0;
      if ((c == 0xE0 && b(1) < 0xA0) || (c == 0xED && b(1) > 0x9F)) return 0;  // overlong, surrogate
      return 3;
    }
    if (c >= 0xF0 && c <= 0xF4) {
      if (!cont(1) || !cont(2) || !cont(3)) return 0;
      if ((c == 0xF0 && b(1) < 0x90) || (c == 0xF4 && b(1) > 0x8F)) return 0;  // overlong, above U+10FFFF
      return 4;
    }
    return 0;
  }

  std::string& out_;
  bool first_ = true;
  bool after_key_ = false;
};

}  // namespace

std::string encode_estimate(const eng::Estimate& e, bool with_explanation) {
  EncodedEstimate both = encode_estimate_both(e, with_explanation);
  return with_explanation ? std::move(both.with_explanation) : std::move(both.plain);
}

EncodedEstimate encode_estimate_both(const eng::Estimate& e, bool with_explanation) {
  EncodedEstimate both;
  std::string& out = both.plain;
  out.reserve(384);
  JsonWriter w(out);
  w.open_object().member("t_s", e.t_s);
  if (e.seq >= 0) w.member("seq", static_cast<std::int64_t>(e.seq));
  w.member("valid", e.valid).member("mode", eng::to_string(e.mode));
  if (e.valid) {
    w.member("lat_deg", e.lat_deg).member("lon_deg", e.lon_deg).member("y_east_m", e.y_east_m);
    w.member("x_north_m", e.x_north_m).member("sigma_m", e.sigma_m);
    w.key("cov_m2").open_object().member("yy", e.cov_yy_m2).member("yx", e.cov_yx_m2).member("xx", e.cov_xx_m2);
    w.close_object();
    w.member("heading_deg", eng::rad_to_deg(e.heading_rad)).member("heading_sigma_deg", eng::rad_to_deg(e.heading_sigma_rad));
    w.member("speed_mps", e.speed_mps).member("speed_sigma_mps", e.speed_sigma_mps);
  }
  if (e.height_m) w.member("height_m", *e.height_m);
  if (e.floor) w.member("floor", *e.floor).member("floor_probability", e.floor_probability);
  w.key("situation").open_object().member("gnss_class", eng::to_string(e.situation.gnss_class));
  w.member("magnetic_disturbance", e.situation.magnetic_disturbance).member("standstill", e.situation.standstill);
  w.member("gait", eng::to_string(e.situation.gait)).close_object();
  w.key("flags").open_array();
  for (const std::string& f : e.flags) w.value(f);
  w.close_array().close_object();
  if (with_explanation) {  // last, so that strip_explanation leaves exactly the text without it
    std::string& full = both.with_explanation;
    full.reserve(out.size() + 1024);
    full.assign(out, 0, out.size() - 1);  // reopen the object for one more member
    full.push_back(',');
    JsonWriter x(full);
    x.key("explanation").open_object().key("readings").open_array();
    for (const eng::ReadingOutcome& r : e.readings) {
      x.open_object().member("reading", r.reading).member("verdict", eng::to_string(r.verdict));
      x.member("sigma", r.sigma).member("used", r.used);
      if (r.update) x.member("filter", eng::to_string(*r.update)).member("test_statistic", r.test_statistic);
      x.close_object();
    }
    x.close_array().key("reasons").open_array();
    for (const eng::Reason& r : e.reasons)
      x.open_object().member("code", r.code).member("rule", r.rule).member("reading", r.reading).member("text", r.text).close_object();
    x.close_array().close_object().close_object();
  }
  return both;
}

std::optional<DecodeError> decode_estimate(const std::string& text, eng::Estimate& out) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return DecodeError{"", "an estimate must be a JSON object", false};
  const auto number = [&](const char* name, double& to) -> bool {
    if (!j.contains(name)) return true;
    if (!j[name].is_number()) return false;
    to = j[name].get<double>();
    return true;
  };
  out = eng::Estimate{};
  if (!j.contains("t_s") || !number("t_s", out.t_s)) return DecodeError{"t_s", "must be a number", false};
  if (j.contains("seq") && j["seq"].is_number_integer()) out.seq = j["seq"].get<std::int64_t>();
  out.valid = j.value("valid", false);
  if (!number("lat_deg", out.lat_deg) || !number("lon_deg", out.lon_deg) || !number("y_east_m", out.y_east_m) ||
      !number("x_north_m", out.x_north_m) || !number("sigma_m", out.sigma_m) ||
      !number("speed_mps", out.speed_mps) || !number("speed_sigma_mps", out.speed_sigma_mps))
    return DecodeError{"", "a number member is not a number", false};
  double heading_deg = 0.0, heading_sigma_deg = 0.0;
  if (!number("heading_deg", heading_deg) || !number("heading_sigma_deg", heading_sigma_deg))
    return DecodeError{"heading_deg", "must be a number", false};
  out.heading_rad = eng::deg_to_rad(heading_deg);
  out.heading_sigma_rad = eng::deg_to_rad(heading_sigma_deg);
  if (j.contains("cov_m2") && j["cov_m2"].is_object()) {
    const json& c = j["cov_m2"];
    out.cov_yy_m2 = c.value("yy", 0.0);
    out.cov_yx_m2 = c.value("yx", 0.0);
    out.cov_xx_m2 = c.value("xx", 0.0);
  }
  if (j.contains("height_m") && j["height_m"].is_number()) out.height_m = j["height_m"].get<double>();
  if (j.contains("floor") && j["floor"].is_number_integer()) out.floor = j["floor"].get<int>();
  out.floor_probability = j.value("floor_probability", 0.0);
  const std::string mode = j.value("mode", "uninitialised");
  for (eng::EstimateMode m : {eng::EstimateMode::uninitialised, eng::EstimateMode::fused,
                              eng::EstimateMode::dead_reckoning, eng::EstimateMode::standstill})
    if (mode == eng::to_string(m)) out.mode = m;
  if (j.contains("flags") && j["flags"].is_array())
    for (const auto& f : j["flags"])
      if (f.is_string()) out.flags.push_back(f.get<std::string>());
  return std::nullopt;
}

std::optional<DecodeError> split_estimate_batch(const std::string& text, std::vector<std::string>& out) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("estimates") || !j["estimates"].is_array())
    return DecodeError{"estimates", "the answer has no estimates array", false};
  out.clear();
  for (const auto& e : j["estimates"]) out.push_back(e.dump());
  return std::nullopt;
}

}  // namespace wikaf::app
