// Coordinate reference systems for georeferenced exports, through PROJ. A georeferenced component
// lives in a local east-north-up frame (merge/georeference.h); CrsTransform maps that frame
// exactly, point by point, to UTM or any projected EPSG CRS, and FitCrsSimilarity finds the
// similarity that comes closest to that map over a component (camera poses can only be moved by a
// similarity; the fit's residuals say what that costs: the Earth's curvature, ~8 cm at 1 km).
//
// Heights: EXIF's GPSAltitude is above mean sea level, so the ENU frame's heights are too. The
// source CRS is WGS 84 + EGM96 height (EPSG:4326+5773); a projected target without a vertical
// CRS keeps those heights and is described as `target + EGM96 height`.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/reconstruction.h"
#include "g3ar/core/sim3.h"

namespace g3ar {

// The EPSG code of the WGS 84 UTM zone of a position: 326zz north of the equator, 327zz south,
// with the Norway (32V) and Svalbard (31X-37X) exceptions. Throws std::invalid_argument for a
// latitude outside UTM's [-80, 84] degrees or a non-finite position.
int UtmEpsgCode(double latitude, double longitude);

// What an export's `--crs` names, whatever its case: the local ENU frame ("enu"), the survey's
// UTM zone ("utm") or an EPSG code ("EPSG:<code>"). Throws std::invalid_argument for anything else.
enum class CrsKind { kLocal, kUtm, kEpsg };
CrsKind CrsKindOf(const std::string& crs);

class CrsTransform {
 public:
  // `origin`: the ENU frame's origin (latitude, longitude in degrees, height in metres above mean
  // sea level). `crs`: "utm" (the origin's zone), "EPSG:<code>" or "EPSG:<horizontal>+<vertical>".
  // Throws std::invalid_argument for "enu", a CRS PROJ does not know, one that is not projected
  // (geographic degrees cannot hold a camera pose) or not in metres, or a non-finite origin.
  CrsTransform(const Eigen::Vector3d& origin, const std::string& crs);
  ~CrsTransform();
  CrsTransform(const CrsTransform&) = delete;
  CrsTransform& operator=(const CrsTransform&) = delete;

  // x east, y north, z up in the ENU frame -> easting, northing, height in the CRS. Throws
  // std::runtime_error when PROJ cannot transform the point.
  Eigen::Vector3d FromEnu(const Eigen::Vector3d& enu) const;
  std::vector<Eigen::Vector3d> FromEnu(const std::vector<Eigen::Vector3d>& enu) const;

  const Eigen::Vector3d& origin() const { return origin_; }
  const std::string& definition() const { return definition_; }  // "EPSG:32617+5773"
  const std::string& name() const { return name_; }              // "WGS 84 / UTM zone 17N + EGM96 height"
  int horizontal_epsg() const { return horizontal_epsg_; }       // 0 when the CRS has no EPSG code
  const std::string& vertical_datum() const { return vertical_datum_; }
  // The CRS as OGC WKT 1 (what LAS 1.4's WKT record and most GIS readers take) and WKT 2.
  const std::string& wkt1() const { return wkt1_; }
  const std::string& wkt2() const { return wkt2_; }
  // PROJ found no exact operation for the heights (a vertical datum without its grid): heights
  // are passed through unchanged.
  bool ballpark_heights() const { return ballpark_heights_; }

 private:
  struct Proj;
  std::unique_ptr<Proj> proj_;
  Eigen::Vector3d origin_;
  std::string definition_, name_, vertical_datum_, wkt1_, wkt2_;
  int horizontal_epsg_ = 0;
  bool ballpark_heights_ = false;
};

// The similarity crs_from_world that best maps `enu_samples` to their exact CRS positions
// (least squares, Umeyama), and how far it is off at the samples.
struct CrsSimilarity {
  Sim3d crs_from_world;
  size_t num_samples = 0;
  double rms_m = 0, max_m = 0;
};
CrsSimilarity FitCrsSimilarity(const CrsTransform& transform, const std::vector<Eigen::Vector3d>& enu_samples);

// Positions that span a component, to fit and check that similarity with: its camera centres, its
// sparse points and, evenly strided, its dense points (at most `max_samples` of those).
std::vector<Eigen::Vector3d> ComponentSamples(const Reconstruction& reconstruction, uint32_t component,
                                              size_t max_samples = 20000);

}  // namespace g3ar
