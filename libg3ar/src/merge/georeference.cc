#include "g3ar/merge/georeference.h"

#include <algorithm>
#include <cmath>
#include <map>

#include <Eigen/SVD>

#include "g3ar/core/error.h"
#include "g3ar/core/geodesy.h"
#include "g3ar/core/logging.h"
#include "g3ar/estimators/sim3_solver.h"

namespace g3ar {

void GeoreferenceOptions::Check() const {
  G3AR_CHECK_ARG(huber_m > 0, "huber_m must be positive, got {}", huber_m);
  G3AR_CHECK_ARG(min_images >= 3, "min_images must be >= 3, got {}", min_images);
  G3AR_CHECK_ARG(min_cross_spread_m >= 0, "min_cross_spread_m must be >= 0, got {}", min_cross_spread_m);
}

std::unordered_map<image_t, Eigen::Vector3d> GpsEnuPositions(const ImageCollection& images) {
  std::unordered_map<image_t, Eigen::Vector3d> positions;
  bool any_gps = false;
  for (const ImageInfo& image : images.images()) any_gps = any_gps || image.gps.has_value();
  if (!any_gps) return positions;
  const EnuFrame enu(EnuOriginOf(images));
  for (const ImageInfo& image : images.images()) {
    if (!image.gps) continue;
    const GpsPosition& gps = *image.gps;
    positions.emplace(image.image_id, enu.EnuFromGeodetic(Eigen::Vector3d(gps.latitude, gps.longitude, gps.altitude)));
  }
  return positions;
}

std::vector<GeoreferenceResult> Georeference(Reconstruction* reconstruction, const ImageCollection& images,
                                             const GeoreferenceOptions& options) {
  options.Check();
  std::vector<GeoreferenceResult> results;
  bool any_gps = false;
  for (const ImageInfo& image : images.images()) any_gps = any_gps || image.gps.has_value();
  if (!any_gps) return results;
  const Eigen::Vector3d origin = EnuOriginOf(images);
  const std::unordered_map<image_t, Eigen::Vector3d> gps_enu = GpsEnuPositions(images);
  std::map<uint32_t, std::vector<size_t>> by_component;
  for (size_t k = 0; k < reconstruction->images.size(); ++k) {
    const RegisteredImage& image = reconstruction->images[k];
    if (images.Image(image.image_id).gps) by_component[image.component].push_back(k);
  }
  for (const auto& [component, members] : by_component) {
    if (members.size() < options.min_images) continue;
    Points3d source(members.size(), 3), target(members.size(), 3);
    for (size_t m = 0; m < members.size(); ++m) {
      const RegisteredImage& image = reconstruction->images[members[m]];
      source.row(m) = image.ProjectionCenter().transpose();
      target.row(m) = gps_enu.at(image.image_id).transpose();
    }
    // Robust spread across the main direction: the median distance to the main line through
    // the median position (a GPS outlier must not make a strip look two-dimensional).
    Eigen::Vector3d middle;
    for (int axis = 0; axis < 3; ++axis) {
      std::vector<double> values(target.col(axis).data(), target.col(axis).data() + target.rows());
      std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
      middle[axis] = values[values.size() / 2];
    }
    const Eigen::MatrixXd centred = target.rowwise() - middle.transpose();
    // The main direction of the horizontal positions, refitted once without the points far off it.
    std::vector<Eigen::Index> keep(static_cast<size_t>(centred.rows()));
    for (size_t m = 0; m < keep.size(); ++m) keep[m] = static_cast<Eigen::Index>(m);
    double cross_spread = 0;
    double main_spread = 0;
    for (int round = 0; round < 2; ++round) {
      Eigen::MatrixXd horizontal(keep.size(), 2);
      for (size_t m = 0; m < keep.size(); ++m) horizontal.row(m) = centred.row(keep[m]).head<2>();
      const Eigen::JacobiSVD<Eigen::MatrixXd> svd(horizontal, Eigen::ComputeThinV);
      main_spread = svd.singularValues()(0);
      const Eigen::Vector2d direction = svd.matrixV().col(0);
      std::vector<double> across(centred.rows());
      for (Eigen::Index m = 0; m < centred.rows(); ++m) {
        const Eigen::Vector2d d = centred.row(m).head<2>().transpose();
        across[m] = (d - d.dot(direction) * direction).norm();
      }
      std::vector<double> sorted = across;
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
      cross_spread = 1.4826 * sorted[sorted.size() / 2];
      keep.clear();
      for (Eigen::Index m = 0; m < centred.rows(); ++m) {
        if (across[m] <= 3.0 * cross_spread + options.huber_m) keep.push_back(m);
      }
      if (keep.size() < 2) break;
    }
    const Eigen::Vector2d spread(main_spread, cross_spread);
    LogDebug("georeference: component {}: {:.1f} m across its main direction", component, cross_spread);
    if (!(spread(0) > 0) || cross_spread < options.min_cross_spread_m) {
      LogWarning("georeference: component {} not georeferenced: its {} GPS positions lie on a line ({:.1f} m across)",
                 component, members.size(), cross_spread);
      continue;
    }
    Sim3SolverOptions solver_options;
    solver_options.delta = options.huber_m;
    solver_options.max_iterations = 50;
    solver_options.confidence_threshold_ratio = 0.0;
    Sim3Result fit;
    try {
      fit = Sim3Solver(solver_options).Solve(source, target, Eigen::VectorXd());
    } catch (const std::invalid_argument& error) {
      // The reconstructed centres themselves are degenerate (a backbone that put them on a line).
      LogWarning("georeference: component {} not georeferenced: {}", component, error.what());
      continue;
    }
    GeoreferenceResult result;
    result.component = component;
    result.origin = origin;
    result.enu_from_world = fit.target_from_source;
    result.num_images = members.size();
    std::vector<double> errors;
    for (size_t m = 0; m < members.size(); ++m) {
      errors.push_back((fit.target_from_source * Eigen::Vector3d(source.row(m).transpose()) -
                        Eigen::Vector3d(target.row(m).transpose()))
                           .norm());
    }
    std::vector<double> sorted = errors;
    std::sort(sorted.begin(), sorted.end());
    for (double e : errors) result.mean_error_m += e / errors.size();
    result.median_error_m = sorted[sorted.size() / 2];
    result.max_error_m = sorted.back();
    // Apply to the whole component: every image (GPS or not) and its points.
    for (RegisteredImage& image : reconstruction->images) {
      if (image.component == component) image.cam_from_world = result.enu_from_world.TransformCameraPose(image.cam_from_world);
    }
    const bool has_component = reconstruction->point_component.size() == reconstruction->NumPoints();
    for (size_t p = 0; p < reconstruction->NumPoints(); ++p) {
      if (has_component && reconstruction->point_component[p] != component) continue;
      if (!has_component && component != 0) continue;
      const Eigen::Vector3d x = reconstruction->points.row(p).transpose().cast<double>();
      reconstruction->points.row(p) = (result.enu_from_world * x).cast<float>().transpose();
    }
    results.push_back(result);
  }
  return results;
}

}  // namespace g3ar
