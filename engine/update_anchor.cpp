#include "engine/update_anchor.hpp"

#include "engine/measurement_models.hpp"

namespace wikaf::engine {

std::optional<ReadingOutcome> update_anchor(Ekf& ekf, const StateLayout& layout, const LocalFrame& frame,
                                            const Anchor& anchor) {
  if (!(anchor.sigma_m > 0)) return std::nullopt;
  const LocalPoint p = frame.to_local(anchor.lat_deg, anchor.lon_deg);
  const double v = 0.5 * anchor.sigma_m * anchor.sigma_m;
  const UpdateResult r =
      ekf.update(AnchorMeasurement(layout), measurement_vector({p.y_east_m, p.x_north_m}), diagonal_noise({v, v}), 0.0);
  return ReadingOutcome{"anchor", Verdict::accept, anchor.sigma_m, r.status == UpdateStatus::applied,
                        r.status, r.test_statistic};
}

}  // namespace wikaf::engine
