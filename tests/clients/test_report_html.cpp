#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "clients/import/getsensordata.hpp"
#include "clients/import/ipin_score.hpp"
#include "clients/import/phone_adapter.hpp"
#include "clients/import/report_html.hpp"
#include "synthetic_log.hpp"

namespace wi = wikaf::import;

namespace {

std::size_t count(const std::string& s, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t p = s.find(what); p != std::string::npos; p = s.find(what, p + 1)) ++n;
  return n;
}

wi::WalkReport synthetic_report(const std::string& name) {
  wikaf::test::SyntheticWalk walk;
  const wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(walk));
  const wi::AdaptedLog adapted = wi::adapt_phone_log(log);
  wi::WalkReport r;
  r.name = name;
  r.subtitle = log.phone.model;
  r.landmarks = log.landmarks;
  r.gnss = log.gnss;
  r.gnss_rejected.assign(log.gnss.size(), false);
  r.gnss_rejected[2] = true;
  r.gnss_rejected[7] = true;
  r.estimate = wi::pdr_baseline(log, adapted);
  r.errors = wi::landmark_errors(r.estimate, r.landmarks);
  r.tracks.push_back({"raw GNSS", "#ff7f0e", wi::raw_gnss_baseline(log), true});
  r.scores.push_back({"steps + heading", wi::summarize(r.errors)});
  return r;
}

}  // namespace

TEST(ReportHtml, SelfContainedWithOnePlotPerWalk) {
  std::vector<wi::WalkReport> walks = {synthetic_report("walk <one> & \"two\""), synthetic_report("walk 2")};
  wi::ReportOptions o;
  o.title = "Test report";
  o.citation = "Torres-Sospedra et al. (2023)";
  o.pooled.push_back({"steps + heading", wi::summarize(walks[0].errors)});
  const std::string html = wi::render_html_report(walks, o);
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_EQ(count(html, "<svg "), 2u);
  EXPECT_EQ(count(html, "</svg>"), 2u);
  EXPECT_EQ(count(html, "<script"), 0u);
  EXPECT_EQ(count(html, "src="), 0u);
  EXPECT_EQ(count(html, "href="), 0u);
  EXPECT_EQ(count(html, "<link"), 0u);
  EXPECT_NE(html.find("walk &lt;one&gt; &amp; &quot;two&quot;"), std::string::npos);
  EXPECT_EQ(html.find("walk <one>"), std::string::npos);
  // Two rejected fixes per walk plus one legend symbol per walk (same stroke colour).
  EXPECT_EQ(count(html, "stroke=\"#d62728\" stroke-width=\"1.2\""), 4u);
  EXPECT_NE(html.find("Torres-Sospedra"), std::string::npos);
  EXPECT_NE(html.find("landmark 3"), std::string::npos);
  EXPECT_EQ(html.find("nan"), std::string::npos);
}

TEST(ReportHtml, WritesAFileAndHandlesEmptyWalks) {
  auto path = std::filesystem::temp_directory_path() / "wikaf_test_report.html";
  std::vector<wi::WalkReport> walks(1);
  walks[0].name = "empty";
  std::string error;
  ASSERT_TRUE(wi::write_html_report(path, walks, {}, &error)) << error;
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  EXPECT_NE(ss.str().find("no ground truth"), std::string::npos);
  std::filesystem::remove(path);
  EXPECT_FALSE(wi::write_html_report("/nonexistent-dir/x/report.html", walks, {}, &error));
  EXPECT_NE(error.find("cannot write"), std::string::npos);
}
