#include "g3ar/core/geodesy.h"

#include <cmath>

#include <Eigen/Geometry>

#include "g3ar/core/error.h"

namespace g3ar {
namespace {

constexpr double kSemiMajor = 6378137.0;
constexpr double kFlattening = 1.0 / 298.257223563;
constexpr double kEccentricitySquared = kFlattening * (2.0 - kFlattening);
constexpr double kDegrees = M_PI / 180.0;

}  // namespace

Eigen::Vector3d EcefFromGeodetic(const Eigen::Vector3d& lat_lon_alt) {
  G3AR_CHECK_ARG(lat_lon_alt.allFinite() && std::abs(lat_lon_alt[0]) <= 90.0,
                 "geodetic position ({}, {}, {}) is not valid", lat_lon_alt[0], lat_lon_alt[1],
                 lat_lon_alt[2]);
  const double lat = lat_lon_alt[0] * kDegrees, lon = lat_lon_alt[1] * kDegrees;
  const double sin_lat = std::sin(lat);
  const double n = kSemiMajor / std::sqrt(1.0 - kEccentricitySquared * sin_lat * sin_lat);
  const double h = lat_lon_alt[2];
  return {(n + h) * std::cos(lat) * std::cos(lon), (n + h) * std::cos(lat) * std::sin(lon),
          (n * (1.0 - kEccentricitySquared) + h) * sin_lat};
}

Eigen::Vector3d GeodeticFromEcef(const Eigen::Vector3d& ecef) {
  const double p = std::hypot(ecef.x(), ecef.y());
  const double lon = std::atan2(ecef.y(), ecef.x());
  double lat = std::atan2(ecef.z(), p * (1.0 - kEccentricitySquared));
  double h = 0;
  for (int iteration = 0; iteration < 10; ++iteration) {
    const double sin_lat = std::sin(lat);
    const double n = kSemiMajor / std::sqrt(1.0 - kEccentricitySquared * sin_lat * sin_lat);
    h = p / std::cos(lat) - n;
    lat = std::atan2(ecef.z(), p * (1.0 - kEccentricitySquared * n / (n + h)));
  }
  return {lat / kDegrees, lon / kDegrees, h};
}

EnuFrame::EnuFrame(const Eigen::Vector3d& origin_lat_lon_alt)
    : origin_(origin_lat_lon_alt), origin_ecef_(EcefFromGeodetic(origin_lat_lon_alt)) {
  const double lat = origin_[0] * kDegrees, lon = origin_[1] * kDegrees;
  enu_from_ecef_ << -std::sin(lon), std::cos(lon), 0,                                     //
      -std::sin(lat) * std::cos(lon), -std::sin(lat) * std::sin(lon), std::cos(lat),    //
      std::cos(lat) * std::cos(lon), std::cos(lat) * std::sin(lon), std::sin(lat);
}

Eigen::Vector3d EnuFrame::EnuFromGeodetic(const Eigen::Vector3d& lat_lon_alt) const {
  return enu_from_ecef_ * (EcefFromGeodetic(lat_lon_alt) - origin_ecef_);
}

Eigen::Vector3d EnuFrame::GeodeticFromEnu(const Eigen::Vector3d& enu) const {
  return GeodeticFromEcef(origin_ecef_ + enu_from_ecef_.transpose() * enu);
}

}  // namespace g3ar
