// WGS84 geodetic <-> ECEF <-> local east-north-up (ENU) conversions, for GPS priors and
// georeferenced output. Angles in degrees, distances in metres.
#pragma once

#include <Eigen/Core>

namespace g3ar {

// (latitude, longitude, ellipsoidal height) -> Earth-centred Earth-fixed.
Eigen::Vector3d EcefFromGeodetic(const Eigen::Vector3d& lat_lon_alt);
// ECEF -> (latitude, longitude, height); iterative, accurate to well below a millimetre.
Eigen::Vector3d GeodeticFromEcef(const Eigen::Vector3d& ecef);

// A local tangent frame at an origin: x east, y north, z up.
class EnuFrame {
 public:
  explicit EnuFrame(const Eigen::Vector3d& origin_lat_lon_alt);
  Eigen::Vector3d EnuFromGeodetic(const Eigen::Vector3d& lat_lon_alt) const;
  Eigen::Vector3d GeodeticFromEnu(const Eigen::Vector3d& enu) const;
  const Eigen::Vector3d& origin() const { return origin_; }

 private:
  Eigen::Vector3d origin_;
  Eigen::Vector3d origin_ecef_;
  Eigen::Matrix3d enu_from_ecef_;
};

}  // namespace g3ar
