// Incremental structure from motion on one chunk (the classical backbone's solver): tracks from
// the verified pairwise matches, an initial pair with enough inliers and parallax (essential
// matrix; for a camera whose focal length no prior gives, the focal length that makes the pair's
// fundamental matrix most nearly essential), then images registered one by one by PnP + RANSAC,
// new tracks triangulated, local bundle adjustment after each image and a global one whenever the
// model has grown by a factor, observations filtered by reprojection error and points by
// triangulation angle. Images that cannot be placed are reported as unregistered, never guessed.
// Indices are local: image i of `images`, camera c of `cameras`.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "g3ar/estimators/bundle_adjustment.h"
#include "g3ar/features/tracks.h"
#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"

namespace g3ar {

struct MapperImage {
  uint32_t camera = 0;
  std::vector<Eigen::Vector2d> keypoints;  // pixels of the camera's image (first pixel centre (0, 0))
};

struct MapperCamera {
  Camera camera;  // initial intrinsics
  bool focal_known = true;  // false: a default guess that the initial pair may re-estimate
};

struct MapperOptions {
  // Initial pair: at least this many essential-matrix inliers with this median triangulation angle.
  int min_init_inliers = 100;
  double min_init_angle_deg = 4.0;  // degrees: median angle between the inliers' rays
  int max_init_pairs = 30;  // candidate pairs tried, by number of matches
  // Registration: PnP RANSAC inliers (count and fraction of the 2D-3D correspondences).
  int min_pnp_inliers = 30;
  double min_pnp_inlier_ratio = 0.25;  // share of the image's 2D-3D correspondences
  // Two-view registration of an image PnP cannot place (few of its keypoints on triangulated
  // points: a strip end, a turn): the pose from its pair with a registered image (at least this
  // many matches on the pose's epipolar lines; 0: off), by the pair's essential matrix scaled by
  // the points it sees or by PnP on those points, >= min_two_view_points of which must agree.
  int min_two_view_inliers = 50;
  int min_two_view_points = 6;  // points the image sees that must agree with the two-view pose
  // RANSAC threshold (pixels) of the essential matrix, PnP and two-view registration.
  double ransac_error_px = 4.0;
  // Observations with a larger reprojection error are dropped; points whose rays meet at less
  // than min_triangulation_angle_deg are not kept.
  double max_reprojection_error_px = 4.0;
  double min_triangulation_angle_deg = 4.0;  // degrees: the widest angle between a point's rays
  // An image keeps its registration (checked after every global adjustment) only with this many
  // observations and this share of the triangulated points its keypoints see: a pose that fits a
  // look-alike part of the model keeps about half, a right one more than 95% (synthetic small).
  int min_image_observations = 15;
  double min_image_inlier_ratio = 0.6;  // share of the seen points an image must keep
  // Local adjustment after each registration: the new image and its best-connected registered
  // neighbours, over the points the new image sees (other poses fixed); 0 images: none.
  int local_ba_images = 3;
  int local_ba_iterations = 5;  // Ceres iterations of each local adjustment
  // Global adjustment whenever the registered images have grown by this factor, and at the end.
  // The intermediate ones stop early (they only keep the model from drifting), the final one
  // runs to the tighter tolerance.
  double global_ba_growth = 1.3;
  int global_ba_iterations = 10;      // Ceres iterations of each intermediate global adjustment
  double global_ba_tolerance = 1e-4;  // function tolerance of intermediate and local adjustments
  int final_ba_iterations = 40;       // Ceres iterations of the final global adjustment
  double final_ba_tolerance = 1e-5;   // function tolerance of the final global adjustment
  // Global adjustments use at most this many points (intermediate ones fewer), the longest tracks
  // (which tie the most images together); the others are re-triangulated from the adjusted
  // cameras afterwards. 0: all points.
  size_t ba_max_points = 15000;
  size_t intermediate_ba_max_points = 6000;  // the same limit for intermediate adjustments
  // Loss, refined intrinsics and threads of every adjustment (iterations and tolerance: above).
  BundleAdjustmentOptions bundle_adjustment;
  // A model registering fewer than min_model_fraction of the images is grown again from an
  // initial pair outside it, up to max_models times; the largest model is returned.
  int max_models = 3;
  double min_model_fraction = 0.8;  // share of the chunk's images a model must register
  // Re-estimate the focal length of cameras without a focal prior from the initial pair.
  bool estimate_unknown_focal = true;
  void Check() const;
};

struct MapperPoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  std::vector<TrackElement> observations;  // image (local index) and keypoint, each within the error limit
  std::vector<double> errors_px;           // reprojection error of each observation
  double max_angle_deg = 0;                // largest angle between two of its rays
};

struct MapperResult {
  std::vector<Camera> cameras;  // refined
  std::vector<bool> registered;
  std::vector<Rigid3d> cam_from_world;  // world: the first initial image's camera frame
  std::vector<MapperPoint> points;
  int init_image1 = -1, init_image2 = -1;
  size_t num_tracks = 0;
  size_t global_adjustments = 0, local_adjustments = 0;
  double mean_reprojection_error_px = 0;
  double seconds_initialization = 0, seconds_registration = 0, seconds_bundle_adjustment = 0;
  size_t NumRegistered() const;
};

// Throws std::runtime_error when no initial pair qualifies (no or too few matches, no parallax:
// e.g. identical images); the message says which condition failed.
MapperResult ReconstructIncrementally(const std::vector<MapperImage>& images, const std::vector<MapperCamera>& cameras,
                                      const std::vector<PairMatches>& pairs, const MapperOptions& options = {});

// The focal length (pixels, same for both images, principal point pp) that makes K^T F K closest
// to an essential matrix (two equal singular values), searched over [min_focal, max_focal].
double FocalFromFundamental(const Eigen::Matrix3d& F, const Eigen::Vector2d& principal_point, double min_focal,
                            double max_focal);

}  // namespace g3ar
