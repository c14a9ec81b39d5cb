// The scenario tests of every rule file (rules/tests/*.json), run through the real ClipsPrefilter.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <iterator>
#include <map>
#include <unistd.h>

#include "clips_test_support.hpp"

namespace wikaf::clips {
namespace {

using testing::rules_dir;

void run_file(const std::string& name) {
  std::map<std::string, std::shared_ptr<const ClipsPrefilter>> by_profile;
  const app::PrefilterForProfile pick = [&](const std::string& profile) -> const engine::Prefilter& {
    if (profile == "paper-table1") return testing::source_prefilter();
    auto& p = by_profile[profile];
    if (!p) p = std::make_shared<const ClipsPrefilter>(rules_dir(), ClipsOptions{profile, 10000});
    return *p;
  };
  const auto results = app::run_scenario_file(rules_dir() / "tests" / name, pick);
  ASSERT_FALSE(results.empty());
  for (const auto& r : results) {
    std::string why;
    for (const auto& f : r.failures) why += "\n  " + f;
    EXPECT_TRUE(r.passed) << name << ": " << r.name << why;
  }
}

TEST(RuleScenarios, Templates) { run_file("templates.json"); }
TEST(RuleScenarios, Gnss) { run_file("gnss.json"); }
TEST(RuleScenarios, Compass) { run_file("compass.json"); }
TEST(RuleScenarios, Steps) { run_file("steps.json"); }
TEST(RuleScenarios, Barometer) { run_file("barometer.json"); }
TEST(RuleScenarios, Situation) { run_file("situation.json"); }
TEST(RuleScenarios, Sigmas) { run_file("sigmas.json"); }

TEST(RuleCheck, TheSourceRuleBasePassesItsOwnCheck) {
  const app::RuleCheckReport report = app::check_rule_base(rules_dir());
  EXPECT_TRUE(report.ok()) << report.to_text();
  EXPECT_TRUE(report.untested_files.empty());
  EXPECT_GE(report.scenarios.size(), 40u);
  EXPECT_EQ(report.files.front(), "templates.clp");
  if (std::getenv("WIKAF_RULES_VERBOSE")) std::cout << report.to_text(true);
}

TEST(RuleCheck, AScenarioCanFail) {
  // The runner must be able to fail: a scenario expecting the wrong verdict.
  const nlohmann::json expect = {{"gnss", {{"0", {{"verdict", "reject"}, {"code", "GNSS_JUMP"}}}}},
                                 {"flags", {"NOPE"}}};
  app::ScenarioInput in;
  in.epoch.t_s = 10;
  in.dt_s = 1;
  in.epoch.gnss.push_back({});
  in.gnss_local.push_back({0, 0.0, 0.0, 2.5});
  const auto failures = app::check_expectations(expect, testing::source_prefilter().assess(in.input()));
  EXPECT_GE(failures.size(), 3u);  // verdict, code, flag (+ the "got" listing)
}

TEST(RuleCheck, AWrongExpectationInAScenarioFileFails) {
  // Every scenario of gnss.json with its expected verdicts turned around must fail.
  std::ifstream in(rules_dir() / "tests" / "gnss.json");
  nlohmann::json doc = nlohmann::json::parse(in);
  for (auto& sc : doc["scenarios"]) {
    for (auto& [slot, e] : sc["expect"]["gnss"].items()) {
      if (e.contains("verdict")) e["verdict"] = e["verdict"] == "reject" ? "accept" : "reject";
    }
  }
  const auto file = std::filesystem::temp_directory_path() / ("wikaf-wrong-" + std::to_string(::getpid()) + ".json");
  std::ofstream(file) << doc.dump();
  const auto results = app::run_scenario_file(
      file, [](const std::string&) -> const engine::Prefilter& { return testing::source_prefilter(); });
  std::filesystem::remove(file);
  ASSERT_EQ(results.size(), doc["scenarios"].size());
  for (const auto& r : results) {
    if (r.name == "clean fixes are accepted" || !r.failures.empty()) continue;
    ADD_FAILURE() << "passed with a wrong expectation: " << r.name;
  }
}

TEST(RuleCheck, ScenarioReadingsHaveTheWireFormatsMembersOnly) {
  const auto refusal = [](const nlohmann::json& sc) -> std::string {
    try {
      app::parse_scenario_input(sc);
    } catch (const std::exception& e) {
      return e.what();
    }
    return "accepted";
  };
  using nlohmann::json;
  EXPECT_EQ(refusal(json{{"epoch", {{"compass", {{{"sensor", 0}, {"azimuth_deg", 1}, {"heading", 2}}}}}}}),
            "epoch.compass[0].heading: unknown field");
  EXPECT_EQ(refusal(json{{"epoch", {{"gnss", {{{"receiver", 0}}, {{"receiver", 1}, {"accuracy", 3}}}}}}}),
            "epoch.gnss[1].accuracy: unknown field");
  EXPECT_EQ(refusal(json{{"epoch", {{"t_s", 1}, {"step", {{"count", 1}}}}}}), "epoch.step: unknown field");
  EXPECT_EQ(refusal(json{{"epoch", {{"steps", {{"count", 1}, {"length", 0.7}}}}}}),
            "epoch.steps.length: unknown field");
  EXPECT_EQ(refusal(json{{"epoch", {{"compass", {{{"sensor", 0}, {"azimuth_deg", 1}, {"azimuth_gon", 1}}}}}}}),
            "epoch.compass[0].azimuth_deg: give exactly one of azimuth_deg and azimuth_gon");
  EXPECT_EQ(refusal(json{{"epoch", {{"compass", {{{"sensor", 0}}}}}}}),
            "epoch.compass[0].azimuth_deg: give exactly one of azimuth_deg and azimuth_gon");
  EXPECT_EQ(refusal(json{{"epoch", {{"gnss", {{{"receiver", 0}, {"course_deg", 1}, {"course_gon", 1}}}}}}}),
            "epoch.gnss[0].course_deg: give at most one of course_deg and course_gon");
  EXPECT_EQ(refusal(json{{"epoch", {{"t_s", 1}, {"compass", {{{"sensor", 0}, {"azimuth_gon", 1}}}}}}}), "accepted");
}

TEST(RuleCheck, ScenarioReadingsTakeTheWireFormatsAngleUnits) {
  // A reading's angles in degrees or gon, as the epoch decoder takes them; radians are refused.
  const nlohmann::json deg = {{"epoch", {{"t_s", 1}, {"compass", {{{"sensor", 0}, {"azimuth_deg", 90}}}}}}};
  EXPECT_NEAR(app::parse_scenario_input(deg).epoch.compass.at(0).azimuth_rad, 1.5707963267948966, 1e-15);
  const nlohmann::json gon = {{"epoch", {{"t_s", 1}, {"compass", {{{"sensor", 0}, {"azimuth_gon", 100}}}}}}};
  EXPECT_NEAR(app::parse_scenario_input(gon).epoch.compass.at(0).azimuth_rad, 1.5707963267948966, 1e-15);
  for (const nlohmann::json& bad : {nlohmann::json{{"epoch", {{"compass", {{{"sensor", 0}, {"azimuth_rad", 1.57}}}}}}},
                                    nlohmann::json{{"epoch", {{"gnss", {{{"receiver", 0}, {"course_rad", 1.0}}}}}}}}) {
    try {
      app::parse_scenario_input(bad);
      ADD_FAILURE() << "accepted " << bad.dump();
    } catch (const std::exception& e) {
      EXPECT_NE(std::string(e.what()).find("_rad': a reading's angles come in degrees or gon"), std::string::npos)
          << e.what();
    }
  }
}

TEST(ClipsPrefilter, ARuleBaseThatNamesItsBaseProfileDefaultJudgesAsTheSameBaseUnderPaperTable1) {
  // Rule bases written before the knowledge base took the engine's profile names call the base
  // sigma table `default` (a service may have stored such an upload): the engine's paper-table1
  // reaches them as their own base, so they judge exactly as the renamed rules do.
  const auto old_dir = std::filesystem::temp_directory_path() / ("wikaf-default-" + std::to_string(::getpid()));
  testing::copy_source_rules(old_dir);
  for (const char* f : {"templates.clp", "sigmas.clp"}) {
    std::ifstream in(old_dir / f);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    for (std::size_t at; (at = text.find("paper-table1")) != std::string::npos;) text.replace(at, 12, "default");
    std::ofstream(old_dir / f) << text;
  }
  const ClipsPrefilter renamed(rules_dir(), ClipsOptions{"paper-table1", 10000});
  const ClipsPrefilter old_names(old_dir, ClipsOptions{"paper-table1", 10000});
  std::filesystem::remove_all(old_dir);
  int epochs = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    std::vector<std::string> a = testing::SimulatedSession(seed).run(renamed);
    std::vector<std::string> b = testing::SimulatedSession(seed).run(old_names);
    ASSERT_EQ(a.size(), b.size());
    for (std::size_t k = 0; k < a.size(); ++k, ++epochs) {
      for (std::size_t at; (at = b[k].find("profile default")) != std::string::npos;)
        b[k].replace(at, 15, "profile paper-table1");
      ASSERT_EQ(a[k], b[k]) << "seed " << seed << ", epoch " << k;
    }
  }
  EXPECT_GT(epochs, 400);
}

TEST(ClipsPrefilter, RawFixesAreMatchedByReceiverNotByIndex) {
  // The session skips fixes it cannot project: gnss_local need not line up with epoch.gnss.
  app::ScenarioInput in;
  in.epoch.t_s = 10;
  in.dt_s = 1;
  engine::GnssFix skipped, b;
  skipped.receiver = 0;
  skipped.satellites = 9;
  b.receiver = 1;
  b.satellites = 0;
  in.epoch.gnss = {skipped, b};
  in.gnss_local = {{1, 0.0, 0.0, 6.0}};
  const engine::PrefilterOutput out = testing::source_prefilter().assess(in.input());
  EXPECT_EQ(out.gnss[1].verdict, engine::Verdict::downweight);
  EXPECT_NE(std::find(out.flags.begin(), out.flags.end(), "GNSS_NO_SATELLITES"), out.flags.end());
}

TEST(ClipsPrefilter, ReportsVersionFilesAndName) {
  const ClipsPrefilter& pf = testing::source_prefilter();
  EXPECT_EQ(pf.version().size(), 16u);
  EXPECT_EQ(pf.name(), "clips " + pf.version());
  ASSERT_EQ(pf.files().size(), 7u);
  EXPECT_EQ(pf.files()[0].filename(), "templates.clp");
  EXPECT_EQ(pf.files()[6].filename(), "sigmas.clp");
  // Loading the same texts again gives the same version but a new generation.
  const ClipsPrefilter again(rules_dir());
  EXPECT_EQ(again.version(), pf.version());
  EXPECT_NE(again.generation(), pf.generation());
}

}  // namespace
}  // namespace wikaf::clips
