#pragma once
// What the load clients share (tests/soak/soak_client.cpp, tests/cluster/cluster_client.cpp): the
// synthetic walk's epochs, deterministic in (session index, seq), and a percentile.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

namespace wikaf::load {

/// Epoch n (seq n, t_s = n s) of synthetic walker k: one GNSS fix, one compass, the step count.
inline std::string epoch_json(int k, long long n) {
  char buf[400];
  std::snprintf(
      buf, sizeof buf,
      R"({"t_s":%lld.0,"seq":%lld,"gnss":[{"receiver":0,"lat_deg":%.8f,"lon_deg":%.8f,"accuracy_m":2.5,"satellites":9}],)"
      R"("compass":[{"sensor":0,"azimuth_deg":%.2f}],"steps":{"count":%lld,"step_length_m":0.7}})",
      n, n, 48.2 + 1.2e-5 * static_cast<double>(n % 3600), 16.37 + 1e-4 * (k % 1000),
      std::fmod(3.0 * static_cast<double>((n / 60) % 120), 360.0), 2 * n);
  return buf;
}

/// The session setup the load clients open their sessions with.
inline constexpr const char* kSessionSetupJson = R"({"origin":{"lat_deg":48.2,"lon_deg":16.37}})";

/// The q-quantile (0..1) of v by rank; 0 for an empty v.
inline double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

}  // namespace wikaf::load
