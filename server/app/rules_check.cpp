#include "server/app/rules_check.hpp"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <cmath>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <stdexcept>

#include "engine/units.hpp"
#include "server/codec/validation.hpp"

#ifdef WIKAF_HAVE_CLIPS
#include "engine/clips/clips_prefilter.hpp"
#endif

namespace wikaf::app {

namespace {

using nlohmann::json;

/// A number member (absent or null: fallback), through the codec's validation idiom; a wrong
/// type throws with the member's path.
std::optional<double> optional_number(const json& j, const char* key) {
  validation::Checker c;
  double v = 0.0;
  if (c.number(j, key, validation::Where{}, v, false, -HUGE_VAL, HUGE_VAL)) return v;
  if (c.error) throw std::runtime_error(c.error->text());
  return std::nullopt;
}

double number(const json& j, const char* key, double fallback) { return optional_number(j, key).value_or(fallback); }

/// A reading's angle as the wire format gives it: NAME_gon or NAME_deg (radians are the engine's,
/// not a client's: NAME_rad is refused, as the epoch decoder refuses it).
std::optional<double> optional_angle(const json& j, const std::string& name) {
  if (j.contains(name + "_rad"))
    throw std::runtime_error("'" + name + "_rad': a reading's angles come in degrees or gon (" + name + "_deg, " +
                             name + "_gon), as in the wire format");
  if (auto v = optional_number(j, (name + "_gon").c_str())) return engine::gon_to_rad(*v);
  if (auto v = optional_number(j, (name + "_deg").c_str())) return engine::deg_to_rad(*v);
  return std::nullopt;
}

int slot_of(const json& j, const char* key) {
  validation::Checker c;
  long long s = 0;
  if (!c.integer(j, key, validation::Where{}, s, false, 0, engine::kSensorSlots - 1) && c.error)
    throw std::runtime_error(c.error->text());
  return static_cast<int>(s);
}

/// A per-slot array [a, b] (null entries allowed) or a single value for slot 0.
template <class F>
void per_slot(const json& j, const char* key, F&& f) {
  auto it = j.find(key);
  if (it == j.end() || it->is_null()) return;
  if (!it->is_array() || it->size() > static_cast<std::size_t>(engine::kSensorSlots))
    throw std::runtime_error(std::string("'") + key + "' must be an array of at most 2 entries");
  for (std::size_t s = 0; s < it->size(); ++s) {
    if (!(*it)[s].is_null()) f(static_cast<int>(s), (*it)[s]);
  }
}

engine::SessionKnowledge::Fix parse_fix(const json& j) {
  engine::SessionKnowledge::Fix f;
  f.valid = true;
  f.t_s = number(j, "t_s", 0.0);
  f.y_east_m = number(j, "y_east_m", 0.0);
  f.x_north_m = number(j, "x_north_m", 0.0);
  return f;
}

const char* kVerdictNames[] = {"accept", "downweight", "reject"};

std::string verdict_name(engine::Verdict v) { return engine::to_string(v); }

/// Refuses a member of a scenario's epoch or reading that the wire format does not have (the
/// scenario's readings sit in the local plane: y_east_m, x_north_m instead of lat_deg, lon_deg),
/// naming it by its path ("epoch.compass[0].azimuth").
void only_members(const json& j, const std::string& path, std::initializer_list<const char*> known) {
  validation::Checker c;
  validation::Where w;
  w.prefix = path;
  if (!j.is_object()) throw std::runtime_error(path.substr(0, path.size() - 1) + ": must be an object");
  if (!c.only(j, w, known)) throw std::runtime_error(c.error->text());
}

/// At most one of the members a and b (exactly one when required), as the wire format's angles.
void one_of(const json& j, const std::string& path, const char* a, const char* b, bool required) {
  const bool has_a = j.contains(a), has_b = j.contains(b);
  if ((has_a && has_b) || (required && !has_a && !has_b))
    throw std::runtime_error(path + a + ": give " + (required ? "exactly" : "at most") + " one of " + a + " and " + b);
}

}  // namespace

ScenarioInput parse_scenario_input(const json& sc) {
  ScenarioInput in;
  if (auto it = sc.find("profile"); it != sc.end()) in.profile = it->get<std::string>();
  const json epoch = sc.value("epoch", json::object());
  only_members(epoch, "epoch.", {"t_s", "seq", "dt_s", "gnss", "compass", "pressure", "steps"});
  in.epoch.t_s = number(epoch, "t_s", 0.0);
  in.epoch.seq = static_cast<std::int64_t>(number(epoch, "seq", -1));
  in.dt_s = number(epoch, "dt_s", 0.0);
  int gi = 0, ci = 0, pi = 0;
  for (const json& g : epoch.value("gnss", json::array())) {
    const std::string at = "epoch.gnss[" + std::to_string(gi++) + "].";
    only_members(g, at,
                 {"receiver", "accuracy_m", "satellites", "hdop", "speed_mps", "course_deg", "course_gon", "course_rad",
                  "y_east_m", "x_north_m"});
    one_of(g, at, "course_deg", "course_gon", false);
    engine::GnssFix fix;
    fix.receiver = slot_of(g, "receiver");
    fix.accuracy_m = optional_number(g, "accuracy_m");
    if (auto s = optional_number(g, "satellites")) fix.satellites = static_cast<int>(*s);
    fix.hdop = optional_number(g, "hdop");
    fix.speed_mps = optional_number(g, "speed_mps");
    fix.course_rad = optional_angle(g, "course");
    engine::LocalFix local;
    local.receiver = fix.receiver;
    local.y_east_m = number(g, "y_east_m", 0.0);
    local.x_north_m = number(g, "x_north_m", 0.0);
    local.accuracy_m = fix.accuracy_m.value_or(in.model.gnss[fix.receiver].default_accuracy_m);
    in.epoch.gnss.push_back(fix);
    in.gnss_local.push_back(local);
  }
  for (const json& c : epoch.value("compass", json::array())) {
    const std::string at = "epoch.compass[" + std::to_string(ci++) + "].";
    only_members(c, at, {"sensor", "azimuth_deg", "azimuth_gon", "azimuth_rad", "field_ut"});
    if (!c.contains("azimuth_rad")) one_of(c, at, "azimuth_deg", "azimuth_gon", true);
    engine::CompassReading r;
    r.sensor = slot_of(c, "sensor");
    auto az = optional_angle(c, "azimuth");
    if (!az) throw std::runtime_error("a compass reading needs azimuth_deg or azimuth_gon");
    r.azimuth_rad = *az;
    r.field_ut = optional_number(c, "field_ut");
    in.epoch.compass.push_back(r);
  }
  for (const json& p : epoch.value("pressure", json::array())) {
    only_members(p, "epoch.pressure[" + std::to_string(pi++) + "].", {"sensor", "pressure_hpa", "temperature_c"});
    engine::PressureReading r;
    r.sensor = slot_of(p, "sensor");
    r.pressure_hpa = number(p, "pressure_hpa", 0.0);
    r.temperature_c = optional_number(p, "temperature_c");
    in.epoch.pressure.push_back(r);
  }
  if (auto it = epoch.find("steps"); it != epoch.end() && !it->is_null()) {
    only_members(*it, "epoch.steps.", {"count", "step_length_m"});
    engine::StepReading s;
    s.count = static_cast<std::int64_t>(number(*it, "count", 0));
    s.step_length_m = optional_number(*it, "step_length_m");
    in.epoch.steps = s;
  }

  const json cx = sc.value("context", json::object());
  per_slot(cx, "last_accepted_fix", [&](int s, const json& j) { in.context.last_accepted_fix[s] = parse_fix(j); });
  per_slot(cx, "last_fix", [&](int s, const json& j) { in.context.last_fix[s] = parse_fix(j); });
  per_slot(cx, "consecutive_gnss_rejections",
           [&](int s, const json& j) { in.context.consecutive_gnss_rejections[s] = j.get<int>(); });
  per_slot(cx, "last_compass_rad", [&](int s, const json& j) { in.context.last_compass_rad[s] = j.get<double>(); });
  per_slot(cx, "last_compass_gon",
           [&](int s, const json& j) { in.context.last_compass_rad[s] = engine::gon_to_rad(j.get<double>()); });
  per_slot(cx, "compass_lag_error_rad",
           [&](int s, const json& j) { in.context.compass_lag_error_rad[s] = j.get<double>(); });
  per_slot(cx, "compass_lag_error_gon",
           [&](int s, const json& j) { in.context.compass_lag_error_rad[s] = engine::gon_to_rad(j.get<double>()); });
  per_slot(cx, "last_pressure_hpa", [&](int s, const json& j) { in.context.last_pressure_hpa[s] = j.get<double>(); });
  in.context.reference_pressure_hpa = optional_number(cx, "reference_pressure_hpa");
  in.context.vertical_speed_mps = optional_number(cx, "vertical_speed_mps");
  if (auto n = optional_number(cx, "last_step_count")) in.context.last_step_count = static_cast<std::int64_t>(*n);
  in.context.last_step_t_s = number(cx, "last_step_t_s", 0.0);
  in.context.last_epoch_t_s = number(cx, "last_epoch_t_s", in.epoch.t_s - in.dt_s);
  in.context.epochs_seen = static_cast<std::int64_t>(number(cx, "epochs_seen", in.dt_s > 0.0 ? 1 : 0));

  if (auto it = sc.find("prediction"); it != sc.end() && !it->is_null()) {
    const json& p = *it;
    engine::Prediction& pr = in.prediction;
    pr.valid = p.value("valid", true);
    pr.y_east_m = number(p, "y_east_m", 0.0);
    pr.x_north_m = number(p, "x_north_m", 0.0);
    pr.cov_yy_m2 = number(p, "cov_yy_m2", 1.0);
    pr.cov_yx_m2 = number(p, "cov_yx_m2", 0.0);
    pr.cov_xx_m2 = number(p, "cov_xx_m2", 1.0);
    pr.heading_rad = optional_angle(p, "heading").value_or(0.0);
    pr.heading_sigma_rad = optional_angle(p, "heading_sigma").value_or(0.0);
    pr.speed_mps = number(p, "speed_mps", 0.0);
    pr.speed_sigma_mps = number(p, "speed_sigma_mps", 0.0);
    per_slot(p, "compass_offset_rad", [&](int s, const json& j) { pr.compass_offset_rad[s] = j.get<double>(); });
    per_slot(p, "compass_offset_gon",
             [&](int s, const json& j) { pr.compass_offset_rad[s] = engine::gon_to_rad(j.get<double>()); });
    per_slot(p, "compass_offset_sigma_rad",
             [&](int s, const json& j) { pr.compass_offset_sigma_rad[s] = j.get<double>(); });
    per_slot(p, "compass_offset_sigma_gon",
             [&](int s, const json& j) { pr.compass_offset_sigma_rad[s] = engine::gon_to_rad(j.get<double>()); });
  }
  return in;
}

std::vector<std::string> check_expectations(const json& expect, const engine::PrefilterOutput& out) {
  std::vector<std::string> failures;
  const auto has_reason = [&out](const std::string& reading, const std::string& code) {
    return std::any_of(out.reasons.begin(), out.reasons.end(), [&](const engine::Reason& r) {
      return r.code == code && (reading.empty() || r.reading == reading);
    });
  };
  const auto check_decision = [&](const std::string& reading, const json& e, const engine::ReadingDecision& d) {
    if (auto it = e.find("verdict"); it != e.end()) {
      const std::string want = it->get<std::string>();
      if (std::find(std::begin(kVerdictNames), std::end(kVerdictNames), want) == std::end(kVerdictNames))
        failures.push_back(reading + ": unknown expected verdict '" + want + "'");
      else if (verdict_name(d.verdict) != want)
        failures.push_back(reading + ": expected " + want + ", got " + verdict_name(d.verdict));
    }
    if (auto it = e.find("code"); it != e.end() && !has_reason(reading, it->get<std::string>()))
      failures.push_back(reading + ": expected a reason with code " + it->get<std::string>());
    if (auto it = e.find("no_code"); it != e.end() && has_reason(reading, it->get<std::string>()))
      failures.push_back(reading + ": expected no reason with code " + it->get<std::string>());
    if (auto it = e.find("code_once"); it != e.end()) {
      const std::string code = it->get<std::string>();
      const auto n = std::count_if(out.reasons.begin(), out.reasons.end(),
                                   [&](const engine::Reason& r) { return r.code == code && r.reading == reading; });
      if (n != 1)
        failures.push_back(reading + ": expected exactly one reason with code " + code + ", got " + std::to_string(n));
    }
    const auto text_has = [&](const std::string& part) {
      return std::any_of(out.reasons.begin(), out.reasons.end(), [&](const engine::Reason& r) {
        return r.reading == reading && r.text.find(part) != std::string::npos;
      });
    };
    if (auto it = e.find("text_contains"); it != e.end() && !text_has(it->get<std::string>()))
      failures.push_back(reading + ": expected a reason whose text contains '" + it->get<std::string>() + "'");
    if (auto it = e.find("no_text_contains"); it != e.end() && text_has(it->get<std::string>()))
      failures.push_back(reading + ": expected no reason whose text contains '" + it->get<std::string>() + "'");
    if (auto v = optional_number(e, "sigma_min"); v && !(d.sigma >= *v))
      failures.push_back(reading + ": expected sigma >= " + std::to_string(*v) + ", got " + std::to_string(d.sigma));
    if (auto v = optional_number(e, "sigma_max"); v && !(d.sigma <= *v))
      failures.push_back(reading + ": expected sigma <= " + std::to_string(*v) + ", got " + std::to_string(d.sigma));
  };
  const auto check_slots = [&](const char* sensor,
                               const std::array<engine::ReadingDecision, engine::kSensorSlots>& ds) {
    auto it = expect.find(sensor);
    if (it == expect.end()) return;
    for (const auto& [key, e] : it->items()) {
      const int s = std::stoi(key);
      if (s < 0 || s >= engine::kSensorSlots) {
        failures.push_back(std::string("expect.") + sensor + ": no slot " + key);
        continue;
      }
      check_decision(std::string(sensor) + "[" + key + "]", e, ds[s]);
    }
  };
  check_slots("gnss", out.gnss);
  check_slots("compass", out.compass);
  check_slots("pressure", out.pressure);
  if (auto it = expect.find("steps"); it != expect.end()) check_decision("steps", *it, out.steps);
  if (auto it = expect.find("situation"); it != expect.end()) {
    const json& s = *it;
    if (auto c = s.find("gnss_class");
        c != s.end() && c->get<std::string>() != engine::to_string(out.situation.gnss_class))
      failures.push_back("situation: expected GNSS class " + c->get<std::string>() + ", got " +
                         engine::to_string(out.situation.gnss_class));
    if (auto m = s.find("magnetic_disturbance"); m != s.end() && m->get<bool>() != out.situation.magnetic_disturbance)
      failures.push_back(std::string("situation: expected magnetic_disturbance ") +
                         (m->get<bool>() ? "true" : "false"));
    if (auto m = s.find("standstill"); m != s.end() && m->get<bool>() != out.situation.standstill)
      failures.push_back(std::string("situation: expected standstill ") + (m->get<bool>() ? "true" : "false"));
    if (auto g = s.find("gait"); g != s.end() && g->get<std::string>() != engine::to_string(out.situation.gait))
      failures.push_back("situation: expected gait " + g->get<std::string>() + ", got " +
                         engine::to_string(out.situation.gait));
    if (auto v = s.find("vertical"); v != s.end() && v->get<std::string>() != engine::to_string(out.situation.vertical))
      failures.push_back("situation: expected vertical " + v->get<std::string>() + ", got " +
                         engine::to_string(out.situation.vertical));
  }
  const auto has_flag = [&out](const std::string& code) {
    return std::find(out.flags.begin(), out.flags.end(), code) != out.flags.end();
  };
  for (const json& f : expect.value("flags", json::array()))
    if (!has_flag(f.get<std::string>())) failures.push_back("expected the flag " + f.get<std::string>());
  for (const json& f : expect.value("no_flags", json::array()))
    if (has_flag(f.get<std::string>())) failures.push_back("expected no flag " + f.get<std::string>());
  if (auto it = expect.find("only_flags"); it != expect.end()) {
    std::set<std::string> want;
    for (const json& f : *it) want.insert(f.get<std::string>());
    for (const std::string& f : out.flags)
      if (!want.count(f)) failures.push_back("unexpected flag " + f);
  }
  for (const json& f : expect.value("reasons", json::array()))
    if (!has_reason("", f.get<std::string>()))
      failures.push_back("expected a reason with code " + f.get<std::string>());
  if (expect.value("no_empty_texts", true)) {
    for (const engine::Reason& r : out.reasons)
      if (r.text.empty()) failures.push_back("the reason " + r.code + " (rule " + r.rule + ") has no text");
  }
  if (!failures.empty()) {
    std::string got = "got flags [";
    for (std::size_t i = 0; i < out.flags.size(); ++i) got += (i ? ", " : "") + out.flags[i];
    got += "]";
    for (const engine::Reason& r : out.reasons)
      got += "\n      " + r.reading + " " + r.code + " (" + r.rule + "): " + r.text;
    failures.push_back(got);
  }
  return failures;
}

std::vector<ScenarioResult> run_scenario_file(const std::filesystem::path& file,
                                              const PrefilterForProfile& prefilter_for) {
  std::vector<ScenarioResult> results;
  json doc;
  try {
    std::ifstream f(file);
    if (!f) throw std::runtime_error("cannot open the file");
    doc = json::parse(f, nullptr, true, /*ignore_comments=*/true);
  } catch (const std::exception& e) {
    ScenarioResult r;
    r.file = file.string();
    r.name = "(file)";
    r.failures.push_back(std::string("cannot read the scenario file: ") + e.what());
    results.push_back(std::move(r));
    return results;
  }
  const json base = doc.value("base", json::object());
  const json scenarios = doc.value("scenarios", json::array());
  if (scenarios.empty()) {
    ScenarioResult r;
    r.file = file.string();
    r.name = "(file)";
    r.failures.push_back("the file has no scenarios");
    results.push_back(std::move(r));
  }
  for (const json& sc_in : scenarios) {
    ScenarioResult r;
    r.file = file.string();
    r.name = sc_in.value("name", std::string("(unnamed)"));
    try {
      json sc = base;
      sc.merge_patch(sc_in);
      const ScenarioInput in = parse_scenario_input(sc);
      const engine::PrefilterOutput out = prefilter_for(in.profile).assess(in.input());
      auto it = sc.find("expect");
      if (it == sc.end()) throw std::runtime_error("the scenario has no 'expect'");
      r.failures = check_expectations(*it, out);
      std::string flags = "flags:";
      for (const std::string& f : out.flags) flags += " " + f;
      r.explanation.push_back(flags);
      for (const engine::Reason& reason : out.reasons)
        r.explanation.push_back(reason.reading + " " + reason.code + " (" + reason.rule + "): " + reason.text);
    } catch (const std::exception& e) {
      r.failures.push_back(e.what());
    }
    r.passed = r.failures.empty();
    results.push_back(std::move(r));
  }
  return results;
}

std::size_t RuleCheckReport::passed() const {
  return static_cast<std::size_t>(
      std::count_if(scenarios.begin(), scenarios.end(), [](const auto& s) { return s.passed; }));
}
std::size_t RuleCheckReport::failed() const { return scenarios.size() - passed(); }
bool RuleCheckReport::ok() const { return loaded && !scenarios.empty() && failed() == 0 && untested_files.empty(); }

std::string RuleCheckReport::to_text(bool verbose) const {
  std::ostringstream o;
  o << "rule base " << dir.string();
  if (loaded) o << " (version " << version << ", " << files.size() << " files)";
  o << "\n";
  if (!loaded) {
    o << "DOES NOT LOAD:\n";
    for (const auto& e : load_errors) o << "  " << e << "\n";
  }
  for (const auto& s : scenarios) {
    if (s.passed && !verbose) continue;
    o << (s.passed ? "ok   " : "FAIL ") << std::filesystem::path(s.file).filename().string() << ": " << s.name << "\n";
    for (const auto& f : s.failures) o << "    " << f << "\n";
    if (verbose)
      for (const auto& e : s.explanation) o << "      " << e << "\n";
  }
  for (const auto& f : untested_files) o << "UNTESTED " << f << ": no scenario file names it in \"rule_file\"\n";
  for (const auto& w : warnings) o << "WARNING " << w << "\n";
  o << (ok() ? "OK" : "FAILED") << ": " << passed() << " of " << scenarios.size() << " scenarios passed\n";
  return o.str();
}

std::string RuleCheckReport::to_json() const {
  nlohmann::json scenarios_json = nlohmann::json::array();
  for (const auto& s : scenarios)
    scenarios_json.push_back({{"file", std::filesystem::path(s.file).filename().string()},
                              {"name", s.name},
                              {"passed", s.passed},
                              {"failures", s.failures}});
  // File names relative to the rule base (an uploaded one is checked in a temporary directory).
  std::vector<std::string> errors = load_errors;
  const std::string prefix = dir.string() + "/";
  for (std::string& e : errors)
    for (std::size_t at; !dir.empty() && (at = e.find(prefix)) != std::string::npos;) e.erase(at, prefix.size());
  const nlohmann::json j = {{"loaded", loaded},      {"ok", ok()},
                            {"version", version},    {"files", files},
                            {"load_errors", errors}, {"untested_files", untested_files},
                            {"warnings", warnings},  {"passed", passed()},
                            {"failed", failed()},    {"scenarios", scenarios_json}};
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

#ifdef WIKAF_HAVE_CLIPS
namespace {

/// The rules' actions (the text after each defrule's "=>"), comments removed, from the texts the
/// rule base was loaded from.
std::string rule_actions(const clips::ClipsPrefilter& rb) {
  std::string all;
  for (const auto& [path, source] : rb.sources()) {
    std::istringstream in(source);
    std::string text, line;
    while (std::getline(in, line)) text += line.substr(0, line.find(';')) + "\n";
    for (std::size_t at = 0; (at = text.find("(defrule", at)) != std::string::npos;) {
      const std::size_t arrow = text.find("=>", at);
      if (arrow == std::string::npos) break;
      const std::size_t next = text.find("(defrule", arrow);
      all += text.substr(arrow, next == std::string::npos ? std::string::npos : next - arrow);
      at = arrow;
    }
  }
  return all;
}

/// A slot of an input template that the bridge does not fill is either set by a rule's action
/// (modify, assert) or read by rules that only ever see its default: the latter is worth a warning.
std::vector<std::string> unfilled_slot_warnings(const clips::ClipsPrefilter& rb) {
  std::vector<std::string> out;
  const std::string actions = rule_actions(rb);
  for (const std::string& qualified : rb.unfilled_input_slots()) {
    const std::string slot = qualified.substr(qualified.find('.') + 1);
    bool set_by_a_rule = false;
    for (const char* after : {" ", ")", "\t", "\n"})
      set_by_a_rule = set_by_a_rule || actions.find("(" + slot + after) != std::string::npos;
    if (!set_by_a_rule)
      out.push_back("slot " + qualified +
                    ": the bridge does not fill it and no rule's action sets it, so rules reading it see only its "
                    "default (a misspelt slot name?)");
  }
  return out;
}

}  // namespace
#endif

RuleCheckReport check_rule_base(const std::filesystem::path& dir, const RuleCheckOptions& options) {
  RuleCheckReport report;
  report.dir = dir;
#ifdef WIKAF_HAVE_CLIPS
  clips::LoadResult base = clips::ClipsPrefilter::load(dir);
  if (!base.ok()) {
    for (const auto& e : base.errors) report.load_errors.push_back(e.to_string());
    return report;
  }
  report.loaded = true;
  report.version = base.prefilter->version();
  for (const auto& f : base.prefilter->files()) report.files.push_back(f.filename().string());
  std::map<std::string, std::shared_ptr<const clips::ClipsPrefilter>> by_profile;
  by_profile["paper-table1"] = base.prefilter;
  const PrefilterForProfile prefilter_for = [&](const std::string& profile) -> const engine::Prefilter& {
    auto it = by_profile.find(profile);
    if (it == by_profile.end()) {
      clips::ClipsOptions o;
      o.profile = profile;
      clips::LoadResult r = clips::ClipsPrefilter::load(dir, o);
      if (!r.ok())
        throw std::runtime_error("the rule base does not load for profile " + profile + ": " + r.error_text());
      it = by_profile.emplace(profile, r.prefilter).first;
    }
    return *it->second;
  };
  const std::filesystem::path tests = options.tests_dir.empty() ? dir / "tests" : options.tests_dir;
  std::vector<std::filesystem::path> scenario_files;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(tests, ec))
    if (entry.is_regular_file() && entry.path().extension() == ".json") scenario_files.push_back(entry.path());
  std::sort(scenario_files.begin(), scenario_files.end());
  std::set<std::string> tested;
  for (const auto& f : scenario_files) {
    try {
      std::ifstream in(f);
      const json doc = json::parse(in, nullptr, true, true);
      if (auto it = doc.find("rule_file"); it != doc.end()) tested.insert(it->get<std::string>());
    } catch (const std::exception&) {
      // reported by run_scenario_file
    }
    auto results = run_scenario_file(f, prefilter_for);
    report.scenarios.insert(report.scenarios.end(), results.begin(), results.end());
  }
  for (const auto& f : report.files)
    if (!tested.count(f)) report.untested_files.push_back(f);
  report.warnings = unfilled_slot_warnings(*base.prefilter);
#else
  (void)options;
  report.load_errors.push_back("this build has no CLIPS (WIKAF_WITH_CLIPS=OFF)");
#endif
  return report;
}

}  // namespace wikaf::app

// ---- the check in a child process -------------------------------------------------------------

namespace wikaf::app {
namespace {

/// The whole report, for the pipe from the child (to_json leaves out what only to_text shows).
std::string report_to_wire(const RuleCheckReport& r) {
  json scenarios = json::array();
  for (const auto& s : r.scenarios)
    scenarios.push_back({{"file", s.file},
                         {"name", s.name},
                         {"passed", s.passed},
                         {"failures", s.failures},
                         {"explanation", s.explanation}});
  const json j = {{"loaded", r.loaded},           {"version", r.version},   {"files", r.files},
                  {"load_errors", r.load_errors}, {"scenarios", scenarios}, {"untested_files", r.untested_files},
                  {"warnings", r.warnings}};
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

bool report_from_wire(const std::string& text, RuleCheckReport& r) {
  try {
    const json j = json::parse(text);
    r.loaded = j.at("loaded").get<bool>();
    r.version = j.at("version").get<std::string>();
    r.files = j.at("files").get<std::vector<std::string>>();
    r.load_errors = j.at("load_errors").get<std::vector<std::string>>();
    r.untested_files = j.at("untested_files").get<std::vector<std::string>>();
    r.warnings = j.at("warnings").get<std::vector<std::string>>();
    for (const json& s : j.at("scenarios")) {
      ScenarioResult sr;
      sr.file = s.at("file").get<std::string>();
      sr.name = s.at("name").get<std::string>();
      sr.passed = s.at("passed").get<bool>();
      sr.failures = s.at("failures").get<std::vector<std::string>>();
      sr.explanation = s.at("explanation").get<std::vector<std::string>>();
      r.scenarios.push_back(std::move(sr));
    }
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

/// The child's address space now, bytes (/proc/self/statm, read with system calls only).
std::size_t address_space_now() {
  const int fd = ::open("/proc/self/statm", O_RDONLY | O_CLOEXEC);
  if (fd < 0) return 0;
  char buf[64] = {};
  const ssize_t n = ::read(fd, buf, sizeof buf - 1);
  ::close(fd);
  if (n <= 0) return 0;
  return static_cast<std::size_t>(std::strtoull(buf, nullptr, 10)) * static_cast<std::size_t>(::sysconf(_SC_PAGESIZE));
}

[[noreturn]] void run_child(int out_fd, const std::filesystem::path& dir, const RuleCheckOptions& options,
                            const RuleCheckSandbox& limits) {
  // No logging and no lock another thread of the parent might have held: the check only.
  struct rlimit none = {0, 0};
  ::setrlimit(RLIMIT_CORE, &none);
  const auto cpu = static_cast<rlim_t>(std::max(1.0, std::ceil(limits.cpu_s)));
  struct rlimit cpu_limit = {cpu, cpu + 1};
  ::setrlimit(RLIMIT_CPU, &cpu_limit);
  const rlim_t as = static_cast<rlim_t>(address_space_now() + limits.address_space_bytes);
  struct rlimit as_limit = {as, as};
  ::setrlimit(RLIMIT_AS, &as_limit);
  try {
    if (limits.in_child) limits.in_child();
    const std::string wire = report_to_wire(check_rule_base(dir, options));
    for (std::size_t done = 0; done < wire.size();) {
      const ssize_t n = ::write(out_fd, wire.data() + done, wire.size() - done);
      if (n <= 0) ::_exit(4);
      done += static_cast<std::size_t>(n);
    }
  } catch (...) {
    ::_exit(3);
  }
  ::_exit(0);
}

std::string why_refused(int status, bool killed_for_time, const RuleCheckSandbox& limits) {
  char buf[160];
  if (killed_for_time) {
    std::snprintf(buf, sizeof buf, "the check did not finish within %g s and was stopped", limits.wall_s);
  } else if (WIFSIGNALED(status) && WTERMSIG(status) == SIGXCPU) {
    std::snprintf(buf, sizeof buf, "the check ran out of its %g s CPU time", std::max(1.0, std::ceil(limits.cpu_s)));
  } else if (WIFSIGNALED(status)) {
    const char* abbrev = ::sigabbrev_np(WTERMSIG(status));
    std::snprintf(buf, sizeof buf, "the check was killed by SIG%s", abbrev ? abbrev : "?");
  } else if (WIFEXITED(status) && WEXITSTATUS(status) == 3) {
    std::snprintf(buf, sizeof buf, "the check failed (out of memory within its %zu MiB?)",
                  limits.address_space_bytes >> 20);
  } else {
    std::snprintf(buf, sizeof buf, "the check ended with status %d without a report",
                  WIFEXITED(status) ? WEXITSTATUS(status) : -1);
  }
  return buf;
}

}  // namespace

RuleCheckReport check_rule_base_sandboxed(const std::filesystem::path& dir, const RuleCheckOptions& options,
                                          const RuleCheckSandbox& limits) {
  RuleCheckReport refused;
  refused.dir = dir;
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    refused.load_errors.push_back("the check could not start (no pipe)");
    return refused;
  }
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    refused.load_errors.push_back("the check could not start (fork failed)");
    return refused;
  }
  if (pid == 0) {
    ::close(fds[0]);
    run_child(fds[1], dir, options, limits);
  }
  ::close(fds[1]);
  std::string wire;
  bool killed_for_time = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(limits.wall_s);
  for (;;) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) {
      ::kill(pid, SIGKILL);
      killed_for_time = true;
      break;
    }
    struct pollfd p = {fds[0], POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(std::min<long long>(left.count(), 1000)));
    if (ready < 0 && errno != EINTR) break;
    if (ready <= 0) continue;
    char buf[65536];
    const ssize_t n = ::read(fds[0], buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    wire.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
  RuleCheckReport report;
  report.dir = dir;
  if (!killed_for_time && WIFEXITED(status) && WEXITSTATUS(status) == 0 && report_from_wire(wire, report))
    return report;
  refused.load_errors.push_back(why_refused(status, killed_for_time, limits));
  return refused;
}

}  // namespace wikaf::app
