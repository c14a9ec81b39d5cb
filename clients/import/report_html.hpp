#pragma once
// A self-contained HTML evaluation report: one inline-SVG plot per walk (north up, equal scale,
// metres in a local plane at the first landmark) with the ground-truth landmarks and their
// polyline, the raw GNSS fixes (rejected ones marked), the estimate and any further tracks, the
// error at every scored landmark as a thin line, and a table of scores. No scripts, no external
// resources: the file opens offline in any browser.
#include <filesystem>
#include <string>
#include <vector>

#include "clients/import/getsensordata.hpp"
#include "clients/import/ipin_score.hpp"

namespace wikaf::import {

struct ReportTrack {
  std::string label;           ///< legend text, e.g. "RTS smoothed"
  std::string color = "#888";  ///< any CSS colour
  std::vector<EstimateRow> rows;
  bool dashed = false;
};

struct ReportScore {
  std::string label;  ///< e.g. "live filter", "raw GNSS", "steps + heading"
  ScoreSummary summary;
};

struct WalkReport {
  std::string name;                   ///< e.g. the log's file name
  std::string subtitle;               ///< free text (phone model, notes)
  std::vector<Landmark> landmarks;    ///< ground truth (the first is the start)
  std::vector<GnssSample> gnss;       ///< raw fixes as imported
  std::vector<bool> gnss_rejected;    ///< one per fix (true = rejected by the prefilter); may be
                                      ///< empty (none rejected) or shorter (the rest: accepted)
  std::vector<EstimateRow> estimate;  ///< the main estimate (drawn in blue)
  std::vector<LandmarkError> errors;  ///< the estimate's landmark errors (error lines); optional
  std::vector<ReportTrack> tracks;    ///< further tracks (smoothed, baselines)
  std::vector<ReportScore> scores;    ///< table rows
};

struct ReportOptions {
  std::string title = "WiKaF evaluation";
  std::string intro;                ///< paragraph under the title (plain text, escaped)
  std::string citation;             ///< data citation (plain text, escaped)
  std::vector<ReportScore> pooled;  ///< pooled table at the top
  int plot_size_px = 640;           ///< width and height of each plot
  double margin_m = 5.0;            ///< around the ground truth and estimate extent
};

/// The whole report as one HTML string.
std::string render_html_report(const std::vector<WalkReport>& walks, const ReportOptions& options = {});

/// Writes render_html_report to a file; false (and *error) if it cannot be written.
bool write_html_report(const std::filesystem::path& path, const std::vector<WalkReport>& walks,
                       const ReportOptions& options = {}, std::string* error = nullptr);

/// Escapes &, <, >, " and ' for HTML text and attributes.
std::string html_escape(const std::string& text);

}  // namespace wikaf::import
