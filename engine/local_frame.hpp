#pragma once
// WGS84 <-> the session's local plane (X north, Y east, metres), origin per session.
// The only engine file that uses GeographicLib (pimpl in local_frame.cpp).
#include <memory>

namespace wikaf::engine {

struct LocalPoint {
  double y_east_m = 0.0;
  double x_north_m = 0.0;
  double up_m = 0.0;
};

struct GeoPoint {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double height_m = 0.0;
};

class LocalFrame {
 public:
  /// Tangent plane at the origin (WGS84 ellipsoid).
  LocalFrame(double origin_lat_deg, double origin_lon_deg, double origin_height_m = 0.0);
  ~LocalFrame();
  LocalFrame(const LocalFrame& other);
  LocalFrame& operator=(const LocalFrame& other);

  LocalPoint to_local(double lat_deg, double lon_deg, double height_m = 0.0) const;
  GeoPoint to_geo(double y_east_m, double x_north_m, double up_m = 0.0) const;
  GeoPoint origin() const { return origin_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  GeoPoint origin_;
};

}  // namespace wikaf::engine
