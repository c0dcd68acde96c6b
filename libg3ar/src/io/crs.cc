#include "g3ar/io/crs.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <mutex>

#include <Eigen/Geometry>
#include <proj.h>

#include "g3ar/core/error.h"
#include "g3ar/core/geodesy.h"
#include "g3ar/core/logging.h"

namespace g3ar {
namespace {

// What the ENU frame's geodetic coordinates are: WGS 84 latitude / longitude and heights above
// mean sea level, which consumer GPS receivers report on the EGM96 geoid.
constexpr const char* kSourceCrs = "EPSG:4326+5773";
constexpr const char* kMeanSeaLevel = "5773";  // EGM96 height

std::string Lower(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(), [](unsigned char c) { return std::tolower(c); });
  return text;
}

std::string ProjError(PJ_CONTEXT* context) { return proj_context_errno_string(context, proj_context_errno(context)); }

std::string Wkt(PJ_CONTEXT* context, const PJ* crs, PJ_WKT_TYPE type) {
  const char* options[] = {"MULTILINE=NO", nullptr};
  const char* wkt = proj_as_wkt(context, crs, type, options);
  return wkt == nullptr ? std::string() : std::string(wkt);
}

}  // namespace

CrsKind CrsKindOf(const std::string& crs) {
  const std::string lowered = Lower(crs);
  if (lowered == "enu") return CrsKind::kLocal;
  if (lowered == "utm") return CrsKind::kUtm;
  G3AR_CHECK_ARG(lowered.rfind("epsg:", 0) == 0 && lowered.size() > 5, "CRS '{}' is not one of enu, utm or EPSG:<code>",
                 crs);
  return CrsKind::kEpsg;
}

int UtmEpsgCode(double latitude, double longitude) {
  G3AR_CHECK_ARG(std::isfinite(latitude) && std::isfinite(longitude), "position ({}, {}) is not finite", latitude,
                 longitude);
  G3AR_CHECK_ARG(latitude >= -80 && latitude <= 84, "latitude {} lies outside UTM's -80 to 84 degrees", latitude);
  double lon = std::fmod(longitude + 180.0, 360.0);
  if (lon < 0) lon += 360.0;
  lon -= 180.0;  // [-180, 180)
  int zone = static_cast<int>(std::floor((lon + 180.0) / 6.0)) + 1;
  zone = std::clamp(zone, 1, 60);
  if (latitude >= 56 && latitude < 64 && lon >= 3 && lon < 12) zone = 32;  // south-west Norway
  if (latitude >= 72) {                                                      // Svalbard
    if (lon >= 0 && lon < 9) zone = 31;
    else if (lon >= 9 && lon < 21) zone = 33;
    else if (lon >= 21 && lon < 33) zone = 35;
    else if (lon >= 33 && lon < 42) zone = 37;
  }
  return (latitude >= 0 ? 32600 : 32700) + zone;
}

struct CrsTransform::Proj {
  PJ_CONTEXT* context = nullptr;
  PJ* operation = nullptr;  // normalised axis order: (longitude, latitude, height) -> (x, y, z)
  EnuFrame frame;
  std::mutex mutex;  // a PROJ context is not to be used by two threads at once

  explicit Proj(const Eigen::Vector3d& origin) : frame(origin) {}
  ~Proj() {
    if (operation != nullptr) proj_destroy(operation);
    if (context != nullptr) proj_context_destroy(context);
  }
};

CrsTransform::CrsTransform(const Eigen::Vector3d& origin, const std::string& crs) : origin_(origin) {
  G3AR_CHECK_ARG(origin.allFinite() && std::abs(origin.x()) <= 90, "ENU origin ({}, {}, {}) is not a position",
                 origin.x(), origin.y(), origin.z());
  const CrsKind kind = CrsKindOf(crs);
  G3AR_CHECK_ARG(kind != CrsKind::kLocal, "'{}' is the local frame itself: nothing to transform to", crs);
  if (kind == CrsKind::kUtm) {
    definition_ = "EPSG:" + std::to_string(UtmEpsgCode(origin.x(), origin.y())) + "+" + kMeanSeaLevel;
  } else {
    definition_ = "EPSG:" + crs.substr(5);
  }
  proj_ = std::make_unique<Proj>(origin);
  PJ_CONTEXT* context = proj_->context = proj_context_create();
  proj_log_level(context, PJ_LOG_NONE);  // errors are reported through exceptions here
  PJ* target = proj_create(context, definition_.c_str());
  G3AR_CHECK_ARG(target != nullptr, "PROJ does not know the CRS '{}' ({})", crs, ProjError(context));
  std::unique_ptr<PJ, decltype(&proj_destroy)> target_owner(target, &proj_destroy);
  PJ_TYPE type = proj_get_type(target);
  if (type == PJ_TYPE_PROJECTED_CRS && definition_.find('+') == std::string::npos) {
    // Heights stay above mean sea level; say so in the CRS.
    definition_ += std::string("+") + kMeanSeaLevel;
    target = proj_create(context, definition_.c_str());
    G3AR_CHECK_ARG(target != nullptr, "PROJ cannot make the compound CRS '{}' ({})", definition_, ProjError(context));
    target_owner.reset(target);
    type = proj_get_type(target);
  }
  G3AR_CHECK_ARG(type == PJ_TYPE_COMPOUND_CRS, "CRS '{}' ({}) is not a projected CRS: exports need one (e.g. utm)",
                 crs, proj_get_name(target));
  std::unique_ptr<PJ, decltype(&proj_destroy)> horizontal(proj_crs_get_sub_crs(context, target, 0), &proj_destroy);
  std::unique_ptr<PJ, decltype(&proj_destroy)> vertical(proj_crs_get_sub_crs(context, target, 1), &proj_destroy);
  G3AR_CHECK_ARG(horizontal != nullptr && proj_get_type(horizontal.get()) == PJ_TYPE_PROJECTED_CRS,
                 "CRS '{}' ({}) is not a projected CRS: exports need one (e.g. utm)", crs, proj_get_name(target));
  name_ = proj_get_name(target);
  // The similarity and the LAS scale are in metres: a CRS in feet would mix units.
  for (const PJ* sub : {horizontal.get(), vertical.get()}) {
    if (sub == nullptr) continue;
    std::unique_ptr<PJ, decltype(&proj_destroy)> cs(proj_crs_get_coordinate_system(context, sub), &proj_destroy);
    const int axes = cs != nullptr ? proj_cs_get_axis_count(context, cs.get()) : 0;
    G3AR_CHECK_ARG(axes > 0, "PROJ gives no axes for {} ({})", proj_get_name(sub), ProjError(context));
    for (int axis = 0; axis < axes; ++axis) {
      double to_metre = 0;
      const char* unit = nullptr;
      proj_cs_get_axis_info(context, cs.get(), axis, nullptr, nullptr, nullptr, &to_metre, &unit, nullptr, nullptr);
      G3AR_CHECK_ARG(to_metre == 1.0, "CRS '{}' ({}) has axes in {}: exports need a CRS in metres", crs, name_,
                     unit != nullptr ? unit : "an unknown unit");
    }
  }
  if (const char* authority = proj_get_id_auth_name(horizontal.get(), 0);
      authority != nullptr && std::string(authority) == "EPSG") {
    horizontal_epsg_ = std::atoi(proj_get_id_code(horizontal.get(), 0));
  }
  vertical_datum_ = vertical != nullptr ? proj_get_name(vertical.get()) : "";
  wkt1_ = Wkt(context, target, PJ_WKT1_GDAL);
  wkt2_ = Wkt(context, target, PJ_WKT2_2019);
  if (wkt1_.empty() || wkt2_.empty()) {  // a LAS without its CRS would be no use
    G3AR_THROW_RUNTIME("PROJ cannot write {} as WKT ({})", name_, ProjError(context));
  }

  PJ* source = proj_create(context, kSourceCrs);
  if (source == nullptr) {
    G3AR_THROW_RUNTIME("PROJ cannot make {} ({}); is proj-data installed?", kSourceCrs, ProjError(context));
  }
  std::unique_ptr<PJ, decltype(&proj_destroy)> source_owner(source, &proj_destroy);
  const char* exact[] = {"ALLOW_BALLPARK=NO", nullptr};
  PJ* operation = proj_create_crs_to_crs_from_pj(context, source, target, nullptr, exact);
  if (operation == nullptr) {
    // Typically a vertical datum whose geoid grid is not installed: PROJ then keeps the heights.
    operation = proj_create_crs_to_crs_from_pj(context, source, target, nullptr, nullptr);
    ballpark_heights_ = operation != nullptr;
    if (ballpark_heights_) {
      LogWarning("PROJ has no exact transformation from mean sea level heights to {} (no grid for it?); "
                 "heights are written as they are",
                 name_);
    }
  }
  G3AR_CHECK_ARG(operation != nullptr, "PROJ cannot transform {} to '{}' ({})", kSourceCrs, crs, ProjError(context));
  proj_->operation = proj_normalize_for_visualization(context, operation);
  proj_destroy(operation);
  if (proj_->operation == nullptr) {
    G3AR_THROW_RUNTIME("PROJ cannot normalise the axis order of {} ({})", name_, ProjError(context));
  }
}

CrsTransform::~CrsTransform() = default;

Eigen::Vector3d CrsTransform::FromEnu(const Eigen::Vector3d& enu) const { return FromEnu(std::vector{enu}).front(); }

std::vector<Eigen::Vector3d> CrsTransform::FromEnu(const std::vector<Eigen::Vector3d>& enu) const {
  std::vector<Eigen::Vector3d> out;
  out.reserve(enu.size());
  std::lock_guard<std::mutex> lock(proj_->mutex);
  for (const Eigen::Vector3d& point : enu) {
    G3AR_CHECK_ARG(point.allFinite(), "cannot transform a non-finite point to {}", name_);
    const Eigen::Vector3d geodetic = proj_->frame.GeodeticFromEnu(point);
    proj_errno_reset(proj_->operation);
    const PJ_COORD result =
        // Time HUGE_VAL: no epoch (0 would be the year 0 to a time-dependent Helmert step).
        proj_trans(proj_->operation, PJ_FWD, proj_coord(geodetic.y(), geodetic.x(), geodetic.z(), HUGE_VAL));
    const Eigen::Vector3d xyz(result.xyz.x, result.xyz.y, result.xyz.z);
    if (proj_errno(proj_->operation) != 0 || !xyz.allFinite() || std::abs(xyz.x()) > 1e12) {
      G3AR_THROW_RUNTIME("PROJ cannot transform ({:.7f}, {:.7f}, {:.2f}) to {} ({})", geodetic.x(), geodetic.y(),
                         geodetic.z(), name_, proj_errno_string(proj_errno(proj_->operation)));
    }
    out.push_back(xyz);
  }
  return out;
}

CrsSimilarity FitCrsSimilarity(const CrsTransform& transform, const std::vector<Eigen::Vector3d>& enu_samples) {
  G3AR_CHECK_ARG(enu_samples.size() >= 3, "a similarity needs at least 3 samples, got {}", enu_samples.size());
  const std::vector<Eigen::Vector3d> target = transform.FromEnu(enu_samples);
  Eigen::Matrix3Xd from(3, enu_samples.size()), to(3, enu_samples.size());
  for (size_t k = 0; k < enu_samples.size(); ++k) {
    from.col(static_cast<Eigen::Index>(k)) = enu_samples[k];
    to.col(static_cast<Eigen::Index>(k)) = target[k];
  }
  // Centred first: projected coordinates are millions of metres, the survey a few hundred.
  const Eigen::Vector3d to_mean = to.rowwise().mean();
  const Eigen::Matrix4d m = Eigen::umeyama(from, to.colwise() - to_mean, true);
  const double scale = m.block<3, 3>(0, 0).col(0).norm();
  CrsSimilarity fit;
  fit.crs_from_world = Sim3d(scale, Eigen::Quaterniond(m.block<3, 3>(0, 0) / scale).normalized(),
                             m.block<3, 1>(0, 3) + to_mean);
  fit.num_samples = enu_samples.size();
  double sum = 0;
  for (size_t k = 0; k < enu_samples.size(); ++k) {
    const double e = (fit.crs_from_world * enu_samples[k] - target[k]).norm();
    sum += e * e;
    fit.max_m = std::max(fit.max_m, e);
  }
  fit.rms_m = std::sqrt(sum / static_cast<double>(enu_samples.size()));
  return fit;
}

std::vector<Eigen::Vector3d> ComponentSamples(const Reconstruction& reconstruction, uint32_t component,
                                              size_t max_samples) {
  std::vector<Eigen::Vector3d> samples;
  for (const RegisteredImage& image : reconstruction.images) {
    if (image.component == component) samples.push_back(image.ProjectionCenter());
  }
  for (const SparsePoint& point : reconstruction.sparse_points) {
    if (point.component == component && point.position.allFinite()) samples.push_back(point.position);
  }
  const size_t n = reconstruction.NumPoints();
  const bool has_component = reconstruction.point_component.size() == n;
  const size_t stride = std::max<size_t>(1, n / std::max<size_t>(1, max_samples));
  for (size_t p = 0; p < n; p += stride) {
    if (has_component ? reconstruction.point_component[p] != component : component != 0) continue;
    const Eigen::Vector3d x = reconstruction.points.row(static_cast<Eigen::Index>(p)).transpose().cast<double>();
    if (x.allFinite()) samples.push_back(x);
  }
  return samples;
}

}  // namespace g3ar
