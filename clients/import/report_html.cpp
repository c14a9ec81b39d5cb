#include "clients/import/report_html.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>

namespace wikaf::import {
namespace {

std::string num(double v, int decimals = 1) {
  if (!std::isfinite(v)) return "0";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

struct Box {
  double min_e = std::numeric_limits<double>::infinity();
  double max_e = -std::numeric_limits<double>::infinity();
  double min_n = std::numeric_limits<double>::infinity();
  double max_n = -std::numeric_limits<double>::infinity();
  void add(double e, double n) {
    min_e = std::min(min_e, e);
    max_e = std::max(max_e, e);
    min_n = std::min(min_n, n);
    max_n = std::max(max_n, n);
  }
  bool valid() const { return min_e <= max_e; }
};

/// Maps local metres to SVG pixels (north up, equal scale).
struct View {
  double e0 = 0.0, n0 = 0.0, scale = 1.0, size = 640.0, pad = 20.0;
  double x(double e) const { return pad + (e - e0) * scale; }
  double y(double n) const { return size - pad - (n - n0) * scale; }
};

std::string score_table(const std::vector<ReportScore>& scores) {
  if (scores.empty()) return {};
  std::string s =
      "<table><tr><th></th><th>score (p75) m</th><th>median m</th><th>r.m.s. m</th><th>max m</th>"
      "<th>horizontal p75 m</th><th>floor hit</th><th>landmarks</th></tr>\n";
  for (const ReportScore& r : scores) {
    const ScoreSummary& x = r.summary;
    s += "<tr><td>" + html_escape(r.label) + "</td><td><b>" + num(x.p75_m) + "</b></td><td>" + num(x.median_m) +
         "</td><td>" + num(x.rms_m) + "</td><td>" + num(x.max_m) + "</td><td>" + num(x.horizontal_p75_m) + "</td><td>" +
         num(100.0 * x.floor_hit_rate, 0) + " %</td><td>" + std::to_string(x.count) +
         (x.missing ? " (+" + std::to_string(x.missing) + " missing)" : "") + "</td></tr>\n";
  }
  s += "</table>\n";
  return s;
}

std::string polyline(const View& v, const LocalPlane& plane, const std::vector<EstimateRow>& rows,
                     const std::string& color, double width, bool dashed) {
  if (rows.empty()) return {};
  std::string pts;
  pts.reserve(rows.size() * 16);
  for (const EstimateRow& r : rows) {
    double e, n;
    plane.to_local(r.lat_deg, r.lon_deg, e, n);
    pts += num(v.x(e)) + "," + num(v.y(n)) + " ";
  }
  return "<polyline fill=\"none\" stroke=\"" + html_escape(color) + "\" stroke-width=\"" + num(width) + "\"" +
         (dashed ? " stroke-dasharray=\"6 4\"" : "") + " points=\"" + pts + "\"/>\n";
}

std::string walk_svg(const WalkReport& w, const ReportOptions& o) {
  if (w.landmarks.empty()) return "<p>(no ground truth)</p>\n";
  const LocalPlane plane(w.landmarks.front().lat_deg, w.landmarks.front().lon_deg);
  Box box;
  auto add_geo = [&](double lat, double lon) {
    double e, n;
    plane.to_local(lat, lon, e, n);
    box.add(e, n);
  };
  for (const Landmark& m : w.landmarks) add_geo(m.lat_deg, m.lon_deg);
  Box gt = box;
  for (const EstimateRow& r : w.estimate) add_geo(r.lat_deg, r.lon_deg);
  for (const ReportTrack& t : w.tracks)
    for (const EstimateRow& r : t.rows) add_geo(r.lat_deg, r.lon_deg);
  // GNSS fixes widen the view only up to 50 m beyond the ground truth (outliers are clipped).
  for (const GnssSample& g : w.gnss) {
    double e, n;
    plane.to_local(g.lat_deg, g.lon_deg, e, n);
    if (e > gt.min_e - 50.0 && e < gt.max_e + 50.0 && n > gt.min_n - 50.0 && n < gt.max_n + 50.0) box.add(e, n);
  }
  const double size = std::max(200, o.plot_size_px);
  View v;
  v.size = size;
  const double span = std::max({box.max_e - box.min_e, box.max_n - box.min_n, 10.0}) + 2.0 * o.margin_m;
  v.scale = (size - 2.0 * v.pad) / span;
  v.e0 = 0.5 * (box.min_e + box.max_e) - 0.5 * span;
  v.n0 = 0.5 * (box.min_n + box.max_n) - 0.5 * span;

  std::string s = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + num(size, 0) + "\" height=\"" + num(size, 0) +
                  "\" viewBox=\"0 0 " + num(size, 0) + " " + num(size, 0) +
                  "\" style=\"background:#fff;border:1px solid #ccc\">\n";
  // Grid every 10 m.
  const double grid = span > 300 ? 50.0 : 10.0;
  for (double e = std::ceil(v.e0 / grid) * grid; e <= v.e0 + span; e += grid)
    s += "<line x1=\"" + num(v.x(e)) + "\" y1=\"0\" x2=\"" + num(v.x(e)) + "\" y2=\"" + num(size, 0) +
         "\" stroke=\"#eee\"/>\n";
  for (double n = std::ceil(v.n0 / grid) * grid; n <= v.n0 + span; n += grid)
    s += "<line x1=\"0\" y1=\"" + num(v.y(n)) + "\" x2=\"" + num(size, 0) + "\" y2=\"" + num(v.y(n)) +
         "\" stroke=\"#eee\"/>\n";
  // Scale bar and north arrow.
  s += "<line x1=\"" + num(v.pad) + "\" y1=\"" + num(size - 8) + "\" x2=\"" + num(v.pad + grid * v.scale) + "\" y2=\"" +
       num(size - 8) + "\" stroke=\"#000\" stroke-width=\"2\"/><text x=\"" + num(v.pad + grid * v.scale + 4) +
       "\" y=\"" + num(size - 4) + "\" font-size=\"11\">" + num(grid, 0) + " m</text>\n";
  s += "<text x=\"" + num(size - 18) + "\" y=\"16\" font-size=\"13\">N&#8593;</text>\n";

  // Raw GNSS fixes.
  for (std::size_t i = 0; i < w.gnss.size(); ++i) {
    const GnssSample& g = w.gnss[i];
    double e, n;
    plane.to_local(g.lat_deg, g.lon_deg, e, n);
    const double x = v.x(e), y = v.y(n);
    if (x < 0 || y < 0 || x > size || y > size) continue;
    const bool rejected = i < w.gnss_rejected.size() && w.gnss_rejected[i];
    if (rejected) {
      s += "<path d=\"M" + num(x - 3) + "," + num(y - 3) +
           "l6,6m0,-6l-6,6\" stroke=\"#d62728\" stroke-width=\"1.2\"/>\n";
    } else if (g.satellites_in_use == 0) {
      s += "<circle cx=\"" + num(x) + "\" cy=\"" + num(y) + "\" r=\"2.5\" fill=\"none\" stroke=\"#ff7f0e\"/>\n";
    } else {
      s += "<circle cx=\"" + num(x) + "\" cy=\"" + num(y) + "\" r=\"2\" fill=\"#ff7f0e\" fill-opacity=\"0.6\"/>\n";
    }
  }
  // Ground truth polyline and landmarks.
  {
    std::vector<EstimateRow> gt_rows;
    for (const Landmark& m : w.landmarks) gt_rows.push_back(EstimateRow{m.t_s, m.lat_deg, m.lon_deg, m.floor});
    s += polyline(v, plane, gt_rows, "#2ca02c", 2.0, false);
  }
  for (const ReportTrack& t : w.tracks) s += polyline(v, plane, t.rows, t.color, 1.5, t.dashed);
  s += polyline(v, plane, w.estimate, "#1f77b4", 2.0, false);
  for (const LandmarkError& e : w.errors) {
    const Landmark* m = nullptr;
    for (const Landmark& x : w.landmarks)
      if (x.counter == e.counter && x.t_s == e.t_s) m = &x;
    if (!m) continue;
    double e1, n1, e2, n2;
    plane.to_local(m->lat_deg, m->lon_deg, e1, n1);
    plane.to_local(e.est_lat_deg, e.est_lon_deg, e2, n2);
    s += "<line x1=\"" + num(v.x(e1)) + "\" y1=\"" + num(v.y(n1)) + "\" x2=\"" + num(v.x(e2)) + "\" y2=\"" +
         num(v.y(n2)) + "\" stroke=\"#9467bd\" stroke-width=\"1\"/>\n";
  }
  for (std::size_t i = 0; i < w.landmarks.size(); ++i) {
    const Landmark& m = w.landmarks[i];
    double e, n;
    plane.to_local(m.lat_deg, m.lon_deg, e, n);
    const double x = v.x(e), y = v.y(n);
    s += std::string("<") +
         (i == 0 ? "rect x=\"" + num(x - 5) + "\" y=\"" + num(y - 5) + "\" width=\"10\" height=\"10\""
                 : "circle cx=\"" + num(x) + "\" cy=\"" + num(y) + "\" r=\"4\"") +
         " fill=\"#2ca02c\" stroke=\"#000\" stroke-width=\"0.5\"><title>landmark " + std::to_string(m.counter) +
         ", t = " + num(m.t_s) + " s, floor " + std::to_string(m.floor) + "</title></" + (i == 0 ? "rect" : "circle") +
         ">\n";
    s += "<text x=\"" + num(x + 6) + "\" y=\"" + num(y - 6) + "\" font-size=\"10\">" + std::to_string(m.counter) +
         (m.floor != w.landmarks.front().floor || i == 0 ? " (F" + std::to_string(m.floor) + ")" : "") + "</text>\n";
  }
  // Legend.
  double ly = 16;
  auto legend = [&](const std::string& color, const std::string& label, bool dashed) {
    s += "<line x1=\"10\" y1=\"" + num(ly - 4) + "\" x2=\"30\" y2=\"" + num(ly - 4) + "\" stroke=\"" +
         html_escape(color) + "\" stroke-width=\"2\"" + (dashed ? " stroke-dasharray=\"6 4\"" : "") +
         "/><text x=\"34\" y=\"" + num(ly) + "\" font-size=\"11\">" + html_escape(label) + "</text>\n";
    ly += 14;
  };
  legend("#2ca02c", "ground truth (square: start)", false);
  legend("#1f77b4", "estimate", false);
  for (const ReportTrack& t : w.tracks) legend(t.color, t.label, t.dashed);
  legend("#9467bd", "error at landmark", false);
  s += "<circle cx=\"20\" cy=\"" + num(ly - 4) + "\" r=\"2\" fill=\"#ff7f0e\"/><text x=\"34\" y=\"" + num(ly) +
       "\" font-size=\"11\">GNSS fix (open: SatInUse = 0)</text>\n";
  ly += 14;
  s += "<path d=\"M17," + num(ly - 7) + "l6,6m0,-6l-6,6\" stroke=\"#d62728\"/><text x=\"34\" y=\"" + num(ly) +
       "\" font-size=\"11\">rejected fix</text>\n";
  s += "</svg>\n";
  return s;
}

}  // namespace

std::string html_escape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string render_html_report(const std::vector<WalkReport>& walks, const ReportOptions& options) {
  std::string s = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>" +
                  html_escape(options.title) +
                  "</title>\n<style>body{font-family:sans-serif;margin:2em;max-width:1100px}"
                  "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:2px 8px;"
                  "text-align:right}td:first-child{text-align:left}h2{margin-top:2em}.sub{color:#555}</style>\n"
                  "</head><body>\n<h1>" +
                  html_escape(options.title) + "</h1>\n";
  if (!options.intro.empty()) s += "<p>" + html_escape(options.intro) + "</p>\n";
  s += "<p class=\"sub\">Error per landmark after the first = horizontal distance + 15 m &#215; |floor error|; "
       "score = 75th percentile (linear interpolation between order statistics).</p>\n";
  if (!options.pooled.empty()) s += "<h2>Pooled</h2>\n" + score_table(options.pooled);
  for (const WalkReport& w : walks) {
    s += "<h2>" + html_escape(w.name) + "</h2>\n";
    if (!w.subtitle.empty()) s += "<p class=\"sub\">" + html_escape(w.subtitle) + "</p>\n";
    s += score_table(w.scores);
    s += walk_svg(w, options);
  }
  if (!options.citation.empty()) s += "<h2>Data</h2>\n<p>" + html_escape(options.citation) + "</p>\n";
  s += "</body></html>\n";
  return s;
}

bool write_html_report(const std::filesystem::path& path, const std::vector<WalkReport>& walks,
                       const ReportOptions& options, std::string* error) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) {
    if (error) *error = "cannot write " + path.string();
    return false;
  }
  const std::string html = render_html_report(walks, options);
  out.write(html.data(), static_cast<std::streamsize>(html.size()));
  out.close();
  if (!out) {
    if (error) *error = "cannot write " + path.string();
    return false;
  }
  return true;
}

}  // namespace wikaf::import
