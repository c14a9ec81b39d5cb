#include "engine/local_frame.hpp"

#include <GeographicLib/LocalCartesian.hpp>

namespace wikaf::engine {

struct LocalFrame::Impl {
  GeographicLib::LocalCartesian projection;
};

LocalFrame::LocalFrame(double origin_lat_deg, double origin_lon_deg, double origin_height_m)
    : impl_(
          std::make_unique<Impl>(Impl{GeographicLib::LocalCartesian(origin_lat_deg, origin_lon_deg, origin_height_m)})),
      origin_{origin_lat_deg, origin_lon_deg, origin_height_m} {}

LocalFrame::~LocalFrame() = default;
LocalFrame::LocalFrame(const LocalFrame& other) : impl_(std::make_unique<Impl>(*other.impl_)), origin_(other.origin_) {}
LocalFrame& LocalFrame::operator=(const LocalFrame& other) {
  if (this != &other) {
    impl_ = std::make_unique<Impl>(*other.impl_);
    origin_ = other.origin_;
  }
  return *this;
}

LocalPoint LocalFrame::to_local(double lat_deg, double lon_deg, double height_m) const {
  LocalPoint p;
  impl_->projection.Forward(lat_deg, lon_deg, height_m, p.y_east_m, p.x_north_m, p.up_m);
  return p;
}

GeoPoint LocalFrame::to_geo(double y_east_m, double x_north_m, double up_m) const {
  GeoPoint g;
  impl_->projection.Reverse(y_east_m, x_north_m, up_m, g.lat_deg, g.lon_deg, g.height_m);
  return g;
}

}  // namespace wikaf::engine
