// JSON of the simulator's files: scenarios (the form of shared/data/vienna-tg2/scenario.json) and
// the simulated truth of `wikaf simulate`. Its own target (wikaf_codec_sim): the service does not
// link the simulator.
#include "server/codec/scenario_json.hpp"

#include <exception>

#include <nlohmann/json.hpp>

#include "engine/units.hpp"

namespace wikaf::app {

using nlohmann::json;
using nlohmann::ordered_json;
namespace eng = wikaf::engine;

namespace {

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

std::optional<DecodeError> decode_scenario(const std::string& text, eng::Scenario& s) {
  const ordered_json j = ordered_json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return DecodeError{"", "not a JSON object", false};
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
        if (!ok)
          return DecodeError{"route.gnss.class", "unknown GNSS class '" + st.at("class").get<std::string>() + "'"};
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
      s.sections.push_back({r.value("name", ""), r.value("from_m", 0.0), r.value("to_m", 0.0),
                            r.value("paper_gnss", ""), r.value("paper_rms_m", 0.0)});
    }
  } catch (const std::exception& ex) {
    return DecodeError{"", std::string("scenario: ") + ex.what(), false};
  }
  if (s.route.empty()) return DecodeError{"route", "is empty"};
  if (!(s.speed_mps > 0)) return DecodeError{"walker.speed_mps", "must be positive", true};
  if (!(s.epoch_rate_hz > 0)) return DecodeError{"epoch_rate_hz", "must be positive", true};
  return std::nullopt;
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

}  // namespace wikaf::app
