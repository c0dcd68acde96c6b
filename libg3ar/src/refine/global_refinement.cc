#include "g3ar/refine/global_refinement.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <tuple>
#include <unordered_map>
#include <unordered_set>

#include <Eigen/SVD>

#include <fmt/format.h>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/stopwatch.h"
#include "g3ar/core/threading.h"
#include "g3ar/estimators/absolute_pose.h"
#include "g3ar/estimators/bundle_adjustment.h"
#include "g3ar/estimators/sim3_solver.h"

namespace g3ar {
namespace {

constexpr double kDegrees = 180.0 / M_PI;
// Levenberg-Marquardt iterations of a point refined alone (RefineOptions::track_selection_cell_px).
constexpr int kPointIterations = 10;
// A held image that could not be placed again follows this many images nearest it.
constexpr size_t kWeakImageNeighbours = 10;

// The similarity that takes the centres `from` onto `to` (as many, at least 3), or none where
// they are degenerate (on a line, coincident) or the fit is not finite.
std::optional<Sim3d> FitCentres(const std::vector<Eigen::Vector3d>& from, const std::vector<Eigen::Vector3d>& to,
                                const Sim3SolverOptions& options) {
  Points3d source(from.size(), 3), target(to.size(), 3);
  for (size_t k = 0; k < from.size(); ++k) {
    source.row(static_cast<Eigen::Index>(k)) = from[k].transpose();
    target.row(static_cast<Eigen::Index>(k)) = to[k].transpose();
  }
  Sim3d fit;
  try {
    fit = Sim3Solver(options).Solve(source, target, Eigen::VectorXd()).target_from_source;
  } catch (const std::invalid_argument&) {
    return std::nullopt;
  }
  if (!fit.ToMatrix().allFinite() || !(fit.scale > 0)) return std::nullopt;
  return fit;
}

double Median(std::vector<double> values) {
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(mid), values.end());
  return values[mid];
}

// A track within one component: its observations (index into the reconstruction's images, the
// keypoint, the pixel), which of them agree with the point, and the point.
struct GlobalTrack {
  uint32_t component = 0;
  std::vector<uint32_t> image;  // index into Reconstruction::images
  std::vector<uint32_t> keypoint;
  std::vector<Eigen::Vector2d> pixel;
  std::vector<uint8_t> inlier;
  bool triangulated = false;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
};

// A physical camera: image size and the priors that name the lens.
using CameraKey = std::tuple<int, int, double, double, double>;

CameraKey KeyOf(const IntrinsicsPrior& prior, int width, int height) {
  return std::make_tuple(width, height, prior.focal_mm.value_or(-1), prior.focal_35mm.value_or(-1),
                         prior.sensor_width_mm.value_or(-1));
}

// The working model: one camera per intrinsics group, one pose per registered image (those of the
// reconstruction first, in its order, then any registered here).
struct Model {
  std::vector<Camera> cameras;            // integer-centre convention
  std::vector<CameraKey> camera_keys;     // per camera
  std::vector<uint32_t> camera_of_image;  // per registered image
  std::vector<Rigid3d> poses;
  std::vector<image_t> image_ids;
  std::vector<uint32_t> components;
};

// Physical cameras: images of one size whose priors name the same lens (EXIF focal length, 35 mm
// equivalent, sensor width); without priors, one camera per image size.
Model GroupCameras(const Reconstruction& reconstruction, const ImageCollection& images, bool share) {
  Model model;
  std::map<CameraKey, uint32_t> group_of;
  std::vector<std::vector<Camera>> members;
  for (size_t i = 0; i < reconstruction.images.size(); ++i) {
    const RegisteredImage& image = reconstruction.images[i];
    const Camera camera = image.camera.WithConvention(PixelConvention::kIntegerCenters);
    CameraKey key = KeyOf(images.Image(image.image_id).intrinsics, camera.width, camera.height);
    const auto [it, inserted] =
        group_of.emplace(share ? key : std::make_tuple(static_cast<int>(i), -1, 0.0, 0.0, 0.0),
                         static_cast<uint32_t>(members.size()));
    if (inserted) {
      members.emplace_back();
      model.camera_keys.push_back(key);
    }
    members[it->second].push_back(camera);
    model.camera_of_image.push_back(it->second);
    model.poses.push_back(image.cam_from_world);
    model.image_ids.push_back(image.image_id);
    model.components.push_back(image.component);
  }
  for (const std::vector<Camera>& group : members) {
    const auto median = [&](auto field) {
      std::vector<double> values;
      for (const Camera& camera : group) values.push_back(field(camera));
      return Median(values);
    };
    Camera camera = group.front();
    camera.fx = median([](const Camera& c) { return c.fx; });
    camera.fy = camera.fx * median([](const Camera& c) { return c.fy / c.fx; });
    camera.cx = median([](const Camera& c) { return c.cx; });
    camera.cy = median([](const Camera& c) { return c.cy; });
    camera.k1 = median([](const Camera& c) { return c.k1; });
    camera.k2 = median([](const Camera& c) { return c.k2; });
    camera.camera_id = static_cast<camera_t>(model.cameras.size());
    model.cameras.push_back(camera);
  }
  return model;
}

// Tracks over the verified matches between images registered in one component, with their
// keypoints' pixels. Observations whose keypoints cannot be read or are not finite are left out.
std::vector<GlobalTrack> MakeTracks(const Reconstruction& reconstruction, const PairInlierMatches& matches,
                                    const KeypointSource& keypoints, RefineSummary* summary) {
  std::unordered_map<image_t, uint32_t> index_of;
  for (size_t i = 0; i < reconstruction.images.size(); ++i) {
    index_of.emplace(reconstruction.images[i].image_id, static_cast<uint32_t>(i));
  }
  std::vector<PairMatches> pairs;
  for (const auto& [key, list] : matches) {
    const auto id1 = static_cast<image_t>(key >> 32), id2 = static_cast<image_t>(key & 0xffffffffu);
    const auto a = index_of.find(id1), b = index_of.find(id2);
    if (a == index_of.end() || b == index_of.end() || list.empty()) continue;
    if (reconstruction.images[a->second].component != reconstruction.images[b->second].component) continue;
    pairs.push_back({id1, id2, list});
  }
  // A fixed order, whatever the hash map's.
  std::sort(pairs.begin(), pairs.end(), [](const PairMatches& p, const PairMatches& q) {
    return std::tie(p.image_id1, p.image_id2) < std::tie(q.image_id1, q.image_id2);
  });
  const std::vector<std::vector<TrackElement>> tracks = BuildTracks(pairs, 2, &summary->tracks, true);

  std::vector<std::vector<uint32_t>> used(reconstruction.images.size());  // keypoints per image
  for (const auto& track : tracks) {
    for (const TrackElement& element : track) used[index_of.at(element.image_id)].push_back(element.keypoint);
  }
  // Pixels of the used keypoints, image by image (an image's keypoints are read once, then freed).
  std::vector<std::unordered_map<uint32_t, Eigen::Vector2d>> pixels(reconstruction.images.size());
  std::vector<std::string> unreadable;
  for (size_t i = 0; i < used.size(); ++i) {
    if (used[i].empty()) continue;
    const image_t image_id = reconstruction.images[i].image_id;
    Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> points;
    try {
      points = keypoints(image_id);
    } catch (const std::exception& error) {
      unreadable.push_back(fmt::format("image {} ({})", image_id, error.what()));
      continue;
    }
    for (uint32_t k : used[i]) {
      G3AR_CHECK_ARG(k < points.rows(), "refine: image {} has {} keypoints, a match names keypoint {}", image_id,
                     points.rows(), k);
      pixels[i].emplace(k, points.row(k).cast<double>().transpose());
    }
  }
  if (!unreadable.empty()) {
    summary->message += fmt::format("keypoints of {} images could not be read, their observations are left out: {}. ",
                                    unreadable.size(), fmt::join(unreadable, "; "));
  }

  std::vector<GlobalTrack> result;
  result.reserve(tracks.size());
  for (const auto& track : tracks) {
    GlobalTrack global;
    for (const TrackElement& element : track) {
      const uint32_t i = index_of.at(element.image_id);
      const auto it = pixels[i].find(element.keypoint);
      if (it == pixels[i].end()) continue;
      if (!it->second.allFinite()) {
        ++summary->nonfinite_observations;
        continue;
      }
      global.image.push_back(i);
      global.keypoint.push_back(element.keypoint);
      global.pixel.push_back(it->second);
    }
    if (global.image.size() < 2) continue;
    global.component = reconstruction.images[global.image.front()].component;
    global.inlier.assign(global.image.size(), 0);
    result.push_back(std::move(global));
  }
  summary->tracks_in_model = result.size();
  return result;
}

// The components whose gauge the priors can hold: three or more positions on registered images,
// spread across their main horizontal direction by at least the horizontal sigma.
std::set<uint32_t> PriorComponents(const Model& model, const PositionPriors& priors, const RefineOptions& options) {
  std::set<uint32_t> result;
  if (!options.position_prior) return result;
  for (uint32_t component : priors.components) {
    std::vector<Eigen::Vector2d> horizontal;
    for (size_t i = 0; i < model.image_ids.size(); ++i) {
      const auto it = priors.positions.find(model.image_ids[i]);
      if (model.components[i] == component && it != priors.positions.end() && it->second.allFinite()) {
        horizontal.push_back(it->second.head<2>());
      }
    }
    if (horizontal.size() < 3) continue;
    Eigen::MatrixXd centred(horizontal.size(), 2);
    for (size_t k = 0; k < horizontal.size(); ++k) centred.row(k) = horizontal[k].transpose();
    centred.rowwise() -= centred.colwise().mean();
    const Eigen::JacobiSVD<Eigen::MatrixXd> svd(centred);
    const double across = svd.singularValues()(1) / std::sqrt(static_cast<double>(horizontal.size()));
    if (across >= options.prior_sigma_horizontal_m) result.insert(component);
  }
  return result;
}

// Matches of each pair (model indices) under the model's epipolar geometry (defined below).
PairInlierMatches MatchGuidedPairs(const Model& model, const std::vector<std::pair<uint32_t, uint32_t>>& pairs,
                                   const std::vector<std::unordered_map<uint32_t, Eigen::Vector3d>>& points,
                                   const FeatureAccess& access, const RefineOptions& options, int threads,
                                   GuidedMatchingSummary* summary);

class Refiner {
 public:
  Refiner(Model model, std::vector<GlobalTrack> tracks, const RefineOptions& options, const PositionPriors& priors)
      : model_(std::move(model)), tracks_(std::move(tracks)), options_(options),
        threads_(ResolveNumThreads(options.num_threads)), priors_(priors),
        prior_components_(PriorComponents(model_, priors, options)) {}

  const std::set<uint32_t>& prior_components() const { return prior_components_; }

  // Moves each prior component (poses and triangulated points) by the robust similarity from its
  // camera centres to their GPS positions (Huber at twice the horizontal sigma, as the priors):
  // the gauge the priors hold, found in closed form. The adjustment would move it only slowly, by
  // steps its poses' damping (from their reprojection terms) keeps small, and the squared-loss
  // rounds stop on it early.
  // Returns each moved component with its similarity.
  std::vector<std::pair<uint32_t, Sim3d>> AlignToPriors() {
    std::vector<std::pair<uint32_t, Sim3d>> moved;
    for (const uint32_t component : prior_components_) {
      std::vector<Eigen::Vector3d> centres, positions;
      for (size_t i = 0; i < model_.poses.size(); ++i) {
        if (model_.components[i] != component) continue;
        const auto it = priors_.positions.find(model_.image_ids[i]);
        const Eigen::Vector3d centre = model_.poses[i].Inverse().translation;
        if (it == priors_.positions.end() || !it->second.allFinite() || !centre.allFinite()) continue;
        centres.push_back(centre);
        positions.push_back(it->second);
      }
      if (centres.size() < 3) continue;
      Sim3SolverOptions solver_options;
      solver_options.delta = 2 * options_.prior_sigma_horizontal_m;
      solver_options.confidence_threshold_ratio = 0;
      // None for centres on a line or coincident, which PriorComponents already rules out mostly.
      const std::optional<Sim3d> fit = FitCentres(centres, positions, solver_options);
      if (!fit) continue;
      const Sim3d& world_from_model = *fit;
      for (size_t i = 0; i < model_.poses.size(); ++i) {
        if (model_.components[i] != component) continue;
        model_.poses[i] = world_from_model.TransformCameraPose(model_.poses[i]);
      }
      // Triangulated points follow.
      for (GlobalTrack& track : tracks_) {
        if (track.triangulated && track.component == component) {
          track.position = world_from_model * track.position;
        }
      }
      moved.emplace_back(component, world_from_model);
    }
    return moved;
  }

  // Triangulates every track (all: from scratch; else those with registered views that do not
  // agree, keeping the new point only when more views agree). Returns the tracks triangulated.
  size_t Triangulate(bool all) {
    ParallelFor(tracks_.size(), threads_, [&](size_t t) {
      GlobalTrack& track = tracks_[t];
      size_t inliers = 0;
      for (uint8_t v : track.inlier) inliers += v;
      if (!all && track.triangulated && inliers == track.image.size()) return;
      std::vector<TriangulationView> views(track.image.size());
      for (size_t e = 0; e < track.image.size(); ++e) {
        const uint32_t i = track.image[e];
        views[e] = {&model_.cameras[model_.camera_of_image[i]], &model_.poses[i], track.pixel[e]};
      }
      const std::optional<TriangulatedPoint> point = TriangulateRobust(views, options_.triangulation);
      if (!point || (!all && track.triangulated && point->num_inliers <= inliers)) {
        if (all) {
          track.triangulated = false;
          std::fill(track.inlier.begin(), track.inlier.end(), 0);
        }
        return;
      }
      track.triangulated = true;
      track.position = point->position;
      track.inlier = point->inlier;
    });
    size_t triangulated = 0;
    for (const GlobalTrack& track : tracks_) triangulated += track.triangulated ? 1 : 0;
    return triangulated;
  }

  // One bundle adjustment over every triangulated track's agreeing observations; false when the
  // solver failed or the robust cost went up. With `local` (model indices) only those poses and
  // the points they observe are adjusted, every other pose and the intrinsics held. With
  // `select_above` (and no `local`), only the tracks SelectTracks() picks where the triangulated
  // tracks hold more observations than that; RefinePoints() then moves the others' points.
  bool Adjust(RefineRound* round, bool robust, std::optional<size_t> select_above,
              const std::vector<uint32_t>& local = {}, int max_iterations = 0, bool hold_intrinsics = false) {
    std::vector<BundleObservation> observations;
    std::vector<Eigen::Vector3d> points;
    std::vector<uint32_t> point_track;
    std::vector<size_t> per_image(model_.poses.size(), 0);
    std::vector<bool> is_local(local.empty() ? 0 : model_.poses.size(), false);
    for (uint32_t i : local) is_local[i] = true;
    // Empty: every track.
    const std::vector<uint8_t> selected =
        local.empty() && select_above ? SelectTracks(*select_above) : std::vector<uint8_t>();
    for (size_t t = 0; t < tracks_.size(); ++t) {
      const GlobalTrack& track = tracks_[t];
      if (!track.triangulated || (!selected.empty() && !selected[t])) continue;
      if (!local.empty()) {
        bool seen = false;
        for (size_t e = 0; e < track.image.size() && !seen; ++e) seen = track.inlier[e] && is_local[track.image[e]];
        if (!seen) continue;
      }
      const auto p = static_cast<uint32_t>(points.size());
      points.push_back(track.position);
      point_track.push_back(static_cast<uint32_t>(t));
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (!track.inlier[e]) continue;
        observations.push_back({track.image[e], p, track.pixel[e]});
        ++per_image[track.image[e]];
      }
    }
    round->points = points.size();
    round->observations = observations.size();
    if (observations.empty()) return true;

    BundleAdjustmentOptions ba;
    round->robust = robust && options_.loss_scale_px > 0;
    ba.loss_scale_px = round->robust ? options_.loss_scale_px : 0.0;
    ba.refine_focal = options_.refine_focal;
    ba.refine_principal_point = options_.refine_principal_point;
    ba.refine_distortion = options_.refine_distortion;
    ba.refine_k2 = options_.refine_k2;
    ba.max_iterations = max_iterations > 0 ? max_iterations : options_.max_iterations;
    ba.function_tolerance = options_.function_tolerance;
    ba.max_linear_solver_iterations = options_.max_linear_solver_iterations;
    ba.max_consecutive_invalid_steps = options_.max_consecutive_invalid_steps;
    ba.explicit_schur_complement = options_.explicit_schur_complement;
    ba.num_threads = threads_;
    std::vector<BundlePositionPrior> priors;
    const Eigen::Vector3d sigma(options_.prior_sigma_horizontal_m, options_.prior_sigma_horizontal_m,
                                options_.prior_sigma_vertical_m);
    for (size_t i = 0; i < model_.poses.size(); ++i) {
      if (prior_components_.count(model_.components[i]) == 0 || (!local.empty() && !is_local[i])) continue;
      const auto it = priors_.positions.find(model_.image_ids[i]);
      if (it != priors_.positions.end() && it->second.allFinite()) {
        priors.push_back({static_cast<uint32_t>(i), it->second, sigma});
      }
    }
    BundleAdjustmentGauge gauge;
    if (local.empty()) {
      gauge = Gauge(per_image);
      gauge.constant_intrinsics = gauge.constant_intrinsics || hold_intrinsics;
    } else {  // the held poses fix the gauge
      gauge.variable_poses = local;
      gauge.constant_intrinsics = true;
      round->local_images = local.size();
    }
    for (size_t i = 0; i < per_image.size(); ++i) {
      if (per_image[i] > 0 && per_image[i] < static_cast<size_t>(options_.min_image_observations)) {
        gauge.constant_poses.push_back(static_cast<uint32_t>(i));
        ++round->held_images;
      }
    }
    // A failed adjustment changes nothing: BundleAdjust writes only a usable result, which may
    // still have raised the cost or left a pose non-finite.
    const std::vector<Rigid3d> poses_before = model_.poses;
    const std::vector<Camera> cameras_before = model_.cameras;
    const BundleAdjustmentSummary result = BundleAdjust(observations, model_.camera_of_image, &model_.cameras,
                                                        &model_.poses, &points, ba, gauge, priors);
    round->iterations = result.iterations;
    round->priors = result.priors;
    round->initial_prior_rmse_m = result.initial_prior_rmse;
    round->final_prior_rmse_m = result.final_prior_rmse;
    round->initial_rmse_px = result.initial_rmse_px;
    round->final_rmse_px = result.final_rmse_px;
    round->solver_message = result.message;
    round->invalid_steps = result.invalid_steps;
    round->stopped_early = result.stopped_early;
    bool ok = result.usable && result.final_cost <= result.initial_cost * (1 + 1e-9);
    for (const Rigid3d& pose : model_.poses) ok = ok && pose.translation.allFinite() && pose.rotation.coeffs().allFinite();
    if (!ok) {
      round->failed = true;
      if (result.usable) {
        model_.poses = poses_before;
        model_.cameras = cameras_before;
      }
      return false;
    }
    for (size_t p = 0; p < points.size(); ++p) tracks_[point_track[p]].position = points[p];
    if (!selected.empty()) round->points_refined_alone = RefinePoints(selected, ba.loss_scale_px);
    return true;
  }

  // The tracks a full round adjusts (1), as Theia's track selection for bundle adjustment: in
  // each cell of a grid of track_selection_cell_px over every registered image, the best of the
  // triangulated tracks it observes there (the most agreeing views, counted up to 10, then the
  // smallest mean error), then, for an image still observing fewer than
  // track_selection_min_per_image selected tracks, its next best ones cell by cell. Every image
  // keeps points spread over its frame, and the long tracks, which tie many images together, are
  // taken first. Empty: every track (selection off, or no more than `min_observations`
  // observations).
  std::vector<uint8_t> SelectTracks(size_t min_observations) const {
    if (options_.track_selection_cell_px <= 0) return {};
    constexpr size_t kLongTrack = 10;
    std::vector<uint32_t> length(tracks_.size(), 0);
    std::vector<double> error(tracks_.size(), 0);
    ParallelFor(tracks_.size(), threads_, [&](size_t t) {
      const GlobalTrack& track = tracks_[t];
      if (!track.triangulated) return;
      double sum = 0;
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (!track.inlier[e]) continue;
        ++length[t];
        sum += Error(track, e);
      }
      error[t] = length[t] > 0 ? sum / length[t] : 0;
    });
    size_t observations = 0;
    for (uint32_t l : length) observations += l;
    if (observations <= min_observations) return {};
    const auto better = [&](uint32_t a, uint32_t b) {
      const size_t la = std::min<size_t>(length[a], kLongTrack), lb = std::min<size_t>(length[b], kLongTrack);
      if (la != lb) return la > lb;
      if (error[a] != error[b]) return error[a] < error[b];
      return a < b;
    };
    // Per image, its observed tracks as (cell, track), sorted by cell and within it best first.
    const double cell = options_.track_selection_cell_px;
    std::vector<std::vector<std::pair<uint32_t, uint32_t>>> per_image(model_.poses.size());
    for (size_t t = 0; t < tracks_.size(); ++t) {
      const GlobalTrack& track = tracks_[t];
      if (length[t] == 0) continue;
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (!track.inlier[e]) continue;
        const uint32_t i = track.image[e];
        const Camera& camera = model_.cameras[model_.camera_of_image[i]];
        const auto columns = static_cast<uint32_t>(std::ceil(std::max(1, camera.width) / cell));
        const auto column = static_cast<uint32_t>(std::clamp(track.pixel[e].x() / cell, 0.0, columns - 1.0));
        const auto row = static_cast<uint32_t>(std::clamp(track.pixel[e].y() / cell, 0.0, 65535.0));
        per_image[i].emplace_back(row * columns + column, static_cast<uint32_t>(t));
      }
    }
    ParallelFor(per_image.size(), threads_, [&](size_t i) {
      std::sort(per_image[i].begin(), per_image[i].end(), [&](const auto& a, const auto& b) {
        return a.first != b.first ? a.first < b.first : better(a.second, b.second);
      });
    });
    std::vector<uint8_t> selected(tracks_.size(), 0);
    std::vector<size_t> count(model_.poses.size(), 0);
    const auto select = [&](uint32_t t) {
      if (selected[t]) return;
      selected[t] = 1;
      const GlobalTrack& track = tracks_[t];
      for (size_t e = 0; e < track.image.size(); ++e) count[track.image[e]] += track.inlier[e];
    };
    // Each cell's run of entries: where it starts in the image's list.
    std::vector<std::vector<size_t>> runs(per_image.size());
    for (size_t i = 0; i < per_image.size(); ++i) {
      for (size_t k = 0; k < per_image[i].size(); ++k) {
        if (k == 0 || per_image[i][k].first != per_image[i][k - 1].first) runs[i].push_back(k);
      }
      for (size_t start : runs[i]) select(per_image[i][start].second);
    }
    const auto wanted = static_cast<size_t>(std::max(0, options_.track_selection_min_per_image));
    for (size_t i = 0; i < per_image.size(); ++i) {
      const auto& entries = per_image[i];
      for (size_t rank = 1; count[i] < wanted; ++rank) {
        bool any = false;
        for (size_t r = 0; r < runs[i].size() && count[i] < wanted; ++r) {
          const size_t end = r + 1 < runs[i].size() ? runs[i][r + 1] : entries.size();
          if (runs[i][r] + rank >= end) continue;
          any = true;
          select(entries[runs[i][r] + rank].second);
        }
        if (!any) break;
      }
    }
    return selected;
  }

  // Refines the points of the triangulated tracks not `selected` with the cameras held (the
  // round's loss); returns how many.
  size_t RefinePoints(const std::vector<uint8_t>& selected, double loss_scale_px) {
    std::vector<uint8_t> refined(tracks_.size(), 0);
    ParallelFor(tracks_.size(), threads_, [&](size_t t) {
      GlobalTrack& track = tracks_[t];
      if (!track.triangulated || selected[t]) return;
      std::vector<TriangulationView> views;
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (!track.inlier[e]) continue;
        const uint32_t i = track.image[e];
        views.push_back({&model_.cameras[model_.camera_of_image[i]], &model_.poses[i], track.pixel[e]});
      }
      refined[t] = RefinePoint(views, &track.position, kPointIterations, loss_scale_px) ? 1 : 0;
    });
    size_t count = 0;
    for (uint8_t r : refined) count += r;
    return count;
  }

  // Drops observations beyond the error limit and points left with fewer than two views or too
  // small an angle.
  void Filter(RefineRound* round) {
    std::vector<size_t> dropped_observations(tracks_.size(), 0), dropped_points(tracks_.size(), 0);
    const double min_angle = options_.triangulation.min_angle_deg / kDegrees;
    ParallelFor(tracks_.size(), threads_, [&](size_t t) {
      GlobalTrack& track = tracks_[t];
      if (!track.triangulated) return;
      std::vector<Eigen::Vector3d> centers;
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (!track.inlier[e]) continue;
        const uint32_t i = track.image[e];
        if (Error(track, e) > options_.max_reprojection_px) {
          track.inlier[e] = 0;
          ++dropped_observations[t];
        } else {
          centers.push_back(model_.poses[i].Inverse().translation);
        }
      }
      double widest = 0;
      for (size_t a = 0; a < centers.size(); ++a) {
        for (size_t b = a + 1; b < centers.size(); ++b) {
          widest = std::max(widest, RayAngle(track.position, centers[a], centers[b]));
        }
      }
      if (centers.size() < 2 || widest < min_angle) {
        track.triangulated = false;
        std::fill(track.inlier.begin(), track.inlier.end(), 0);
        dropped_points[t] = 1;
      }
    });
    for (size_t t = 0; t < tracks_.size(); ++t) {
      round->filtered_observations += dropped_observations[t];
      round->filtered_points += dropped_points[t];
    }
  }

  // The sparse points of the model as it stands, with the mean error of their observations.
  std::vector<SparsePoint> Points(double* mean_error, size_t* num_observations) const {
    std::vector<SparsePoint> points;
    double sum = 0;
    size_t count = 0;
    for (size_t t = 0; t < tracks_.size(); ++t) {
      const GlobalTrack& track = tracks_[t];
      if (!track.triangulated) continue;
      SparsePoint point;
      point.position = track.position;
      point.component = track.component;
      double error = 0;
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (!track.inlier[e]) continue;
        const double err = Error(track, e);
        error += err;
        point.track.push_back({model_.image_ids[track.image[e]], track.keypoint[e],
                               track.pixel[e].cast<float>()});
      }
      if (point.track.size() < 2) continue;
      point.error_px = error / static_cast<double>(point.track.size());
      sum += error;
      count += point.track.size();
      points.push_back(std::move(point));
    }
    *mean_error = count > 0 ? sum / static_cast<double>(count) : 0.0;
    *num_observations = count;
    return points;
  }

  // Places the images the model lacks by PnP on the triangulated tracks their verified matches
  // with registered images reach, each in the component most of those tracks belong to, with the
  // camera of its best-matched registered image when the priors name the same lens; the placed
  // image's agreeing keypoints join the tracks. The images it cannot place, with the reason.
  std::vector<std::pair<image_t, std::string>> RegisterLeftovers(const ImageCollection& images,
                                                                 const PairInlierMatches& matches,
                                                                 const KeypointSource& keypoints,
                                                                 const FeatureAccess& features,
                                                                 std::vector<image_t>* placed,
                                                                 std::vector<image_t>* gps_checked,
                                                                 size_t* spatial_pairs,
                                                                 std::vector<image_t>* replaced,
                                                                 std::vector<std::pair<image_t, std::string>>* weak) {
    std::unordered_map<image_t, uint32_t> index_of;
    for (uint32_t i = 0; i < model_.image_ids.size(); ++i) index_of.emplace(model_.image_ids[i], i);
    std::unordered_map<uint64_t, uint32_t> track_of;  // (model image << 32 | keypoint) -> track
    std::vector<size_t> observed(model_.image_ids.size(), 0), elements(model_.image_ids.size(), 0);
    for (uint32_t t = 0; t < tracks_.size(); ++t) {
      const GlobalTrack& track = tracks_[t];
      if (!track.triangulated) continue;
      for (size_t e = 0; e < track.image.size(); ++e) {
        ++elements[track.image[e]];
        if (!track.inlier[e]) continue;
        track_of.emplace((uint64_t{track.image[e]} << 32) | track.keypoint[e], t);
        ++observed[track.image[e]];
      }
    }
    // Registered images that fewer than min_image_observations points hold (a rescue chunk placed
    // them, no verified graph pair reaches them, pose-guided matching found nothing under their
    // merged pose): placed again like the leftovers, from the others' points only.
    // Only where two or more images of its component are held by enough points: a model without
    // tracks (no graph: the window baselines) has nothing to place them on.
    weak_.clear();
    const auto enough = [&](uint32_t i) { return observed[i] >= static_cast<size_t>(options_.min_image_observations); };
    std::map<uint32_t, size_t> held_in_component;
    for (uint32_t i = 0; i < observed.size(); ++i) held_in_component[model_.components[i]] += enough(i) ? 1 : 0;
    for (uint32_t i = 0; i < observed.size(); ++i) {
      if (!enough(i) && held_in_component[model_.components[i]] >= 2) weak_.insert(i);
    }
    // Registered images enough points hold but whose own tracks mostly disagree with their pose
    // (fewer than min_image_inlier_ratio of their observations of triangulated points agree): a
    // merged pose metres off that the adjustment could not bring back, the points it still
    // agrees with being the few its error does not move much. Placed again from the others'
    // points; the PnP pose replaces the merged one only when more of them agree with it.
    std::map<uint32_t, size_t> suspects;  // model index -> its agreeing observations
    for (uint32_t i = 0; i < observed.size(); ++i) {
      if (weak_.count(i) > 0 || held_in_component[model_.components[i]] < 3) continue;
      if (elements[i] >= static_cast<size_t>(options_.min_registration_inliers) &&
          static_cast<double>(observed[i]) < options_.min_image_inlier_ratio * static_cast<double>(elements[i])) {
        suspects.emplace(i, observed[i]);
        LogInfo("refine: image {}: {} of its {} observations of triangulated points agree with its pose; placing it "
                "again", images.Label(model_.image_ids[i]), observed[i], elements[i]);
      }
    }
    for (const auto& [i, agreeing] : suspects) weak_.insert(i);
    const auto held = [&](image_t id) {
      const auto it = index_of.find(id);
      return it != index_of.end() && weak_.count(it->second) == 0;
    };
    // Per leftover image: (pair key, whether it is the pair's first image).
    std::map<image_t, std::vector<std::pair<uint64_t, bool>>> leftover_pairs;
    for (const auto& [key, list] : matches) {
      const auto id1 = static_cast<image_t>(key >> 32), id2 = static_cast<image_t>(key & 0xffffffffu);
      const bool in1 = held(id1), in2 = held(id2);
      if (in1 == in2 || list.empty()) continue;
      const image_t other = in1 ? id2 : id1;
      const auto it = index_of.find(other);
      if (it == index_of.end() || weak_.count(it->second) > 0) leftover_pairs[other].emplace_back(key, !in1);
    }
    std::vector<std::pair<image_t, std::string>> unplaced;
    for (const ImageInfo& info : images.images()) {
      if (!held(info.image_id) && leftover_pairs.count(info.image_id) == 0) {
        if (features) {
          leftover_pairs[info.image_id];  // matched with its nearest registered images below
        } else if (index_of.count(info.image_id) == 0) {
          unplaced.emplace_back(info.image_id, "no verified match with a registered image");
        } else {
          weak->emplace_back(info.image_id, "no verified match with a registered image");
        }
      }
    }
    for (const auto& [image_id, pairs] : leftover_pairs) {
      std::string reason;
      bool by_gps = false;
      const auto known = index_of.find(image_id);
      const bool again = known != index_of.end();
      const auto suspect = again ? suspects.find(known->second) : suspects.end();
      const size_t to_beat = suspect != suspects.end() ? suspect->second : 0;
      if (!RegisterLeftover(images, matches, keypoints, features, image_id, pairs, track_of, &reason, &by_gps,
                            spatial_pairs, to_beat)) {
        if (suspect != suspects.end()) {
          LogInfo("refine: image {} keeps its pose: {}", images.Label(image_id), reason);
          continue;
        }
        (again ? *weak : unplaced).emplace_back(image_id, reason);
      } else {
        (again ? *replaced : *placed).push_back(image_id);
        if (by_gps) gps_checked->push_back(image_id);
      }
    }
    weak_.clear();
    std::sort(unplaced.begin(), unplaced.end());
    return unplaced;
  }

  const Model& model() const { return model_; }

  // Moves each of `images` by the similarity that took the `neighbours` images nearest it (by
  // their centres in `before`; of its chunk, `chunk_of` per model index, where it has three or
  // more; else of its component; never one of `images`) from their poses in `before` (per model
  // index) to their poses now: an image the rounds held keeps its place among them, where they
  // may have moved by metres (a chunk's Sim(3) that the merge got wrong). Returns how far each
  // image moved (-1: not moved, too few neighbours or a degenerate fit).
  std::vector<double> FollowNeighbours(const std::vector<image_t>& images, const std::vector<Rigid3d>& before,
                                       const std::vector<chunk_t>& chunk_of, size_t neighbours) {
    std::unordered_map<image_t, size_t> index;
    for (size_t i = 0; i < model_.image_ids.size(); ++i) index.emplace(model_.image_ids[i], i);
    std::unordered_set<size_t> moving;
    for (image_t id : images) {
      if (const auto it = index.find(id); it != index.end()) moving.insert(it->second);
    }
    std::vector<double> moved(images.size(), -1.0);
    Sim3SolverOptions closed_form;
    closed_form.kernel = RobustKernel::kNone;
    closed_form.confidence_threshold_ratio = 0;
    // The neighbours are never among `images`: their poses stay those the rounds left.
    for (size_t k = 0; k < images.size(); ++k) {
      const auto it = index.find(images[k]);
      if (it == index.end() || it->second >= before.size()) continue;
      const size_t i = it->second;
      const Eigen::Vector3d centre = before[i].Inverse().translation;
      std::vector<std::pair<double, size_t>> near, near_in_chunk;
      for (size_t j = 0; j < before.size(); ++j) {
        if (moving.count(j) != 0 || model_.components[j] != model_.components[i]) continue;
        const Eigen::Vector3d from = before[j].Inverse().translation, to = model_.poses[j].Inverse().translation;
        if (!from.allFinite() || !to.allFinite()) continue;
        near.emplace_back((from - centre).squaredNorm(), j);
        if (chunk_of[i] != kInvalidChunkId && chunk_of[j] == chunk_of[i]) near_in_chunk.push_back(near.back());
      }
      if (near_in_chunk.size() >= 3) near = std::move(near_in_chunk);
      if (near.size() < 3) continue;
      const size_t count = std::min(neighbours, near.size());
      std::partial_sort(near.begin(), near.begin() + static_cast<std::ptrdiff_t>(count), near.end());
      std::vector<Eigen::Vector3d> from, to;
      for (size_t n = 0; n < count; ++n) {
        from.push_back(before[near[n].second].Inverse().translation);
        to.push_back(model_.poses[near[n].second].Inverse().translation);
      }
      const std::optional<Sim3d> now_from_before = FitCentres(from, to, closed_form);
      if (!now_from_before) continue;  // neighbours on a line or coincident
      const Eigen::Vector3d held_at = model_.poses[i].Inverse().translation;
      model_.poses[i] = now_from_before->TransformCameraPose(before[i]);
      moved[k] = (model_.poses[i].Inverse().translation - held_at).norm();
    }
    return moved;
  }

  // Model indices of the images with these ids and, for each, the `neighbors` registered images
  // that share the most triangulated points with it (ties: the lower index), sorted.
  std::vector<uint32_t> LocalImages(const std::vector<image_t>& ids, int neighbors) const {
    std::unordered_map<image_t, uint32_t> index;
    for (size_t i = 0; i < model_.image_ids.size(); ++i) index.emplace(model_.image_ids[i], static_cast<uint32_t>(i));
    std::map<uint32_t, std::unordered_map<uint32_t, size_t>> shared;  // seed -> image -> points
    for (image_t id : ids) {
      const auto it = index.find(id);
      if (it != index.end()) shared[it->second];
    }
    std::vector<uint32_t> seeds_here;
    for (const GlobalTrack& track : tracks_) {  // one pass: each track counts once per seed it holds
      if (!track.triangulated) continue;
      seeds_here.clear();
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (track.inlier[e] && shared.count(track.image[e]) > 0) seeds_here.push_back(track.image[e]);
      }
      for (uint32_t seed : seeds_here) {
        auto& counts = shared[seed];
        for (size_t e = 0; e < track.image.size(); ++e) {
          if (track.inlier[e] && track.image[e] != seed) ++counts[track.image[e]];
        }
      }
    }
    std::set<uint32_t> result;
    for (const auto& [seed, counts] : shared) {
      result.insert(seed);
      std::vector<std::pair<size_t, uint32_t>> ranked;  // (max - shared, index): the most shared first
      for (const auto& [image, count] : counts) ranked.emplace_back(std::numeric_limits<size_t>::max() - count, image);
      std::sort(ranked.begin(), ranked.end());
      for (size_t k = 0; k < ranked.size() && k < static_cast<size_t>(neighbors); ++k) result.insert(ranked[k].second);
    }
    return {result.begin(), result.end()};
  }

  // Pose-guided matches of images PnP has just placed (COLMAP's mapper continues a registered
  // image's tracks the same way): each with the images into which the most of its points project
  // (GuidedCandidates), and a match whose other keypoint observes a triangulated track extends
  // that track with the placed image's keypoint, where the keypoint is in no track of the placed
  // image yet, the track has no other keypoint of it, and it lies within max_reprojection_px of
  // the point's projection. Returns the observations added.
  size_t ExtendPlacedTracks(const std::vector<image_t>& placed, const FeatureAccess& features,
                            const KeypointSource& keypoints, const PairInlierMatches& known,
                            GuidedMatchingSummary* summary) {
    std::unordered_set<uint32_t> indices;
    for (image_t id : placed) {
      if (const uint32_t i = IndexOf(id); i < model_.image_ids.size()) indices.insert(i);
    }
    std::vector<std::pair<uint32_t, uint32_t>> pairs;
    for (const auto& pair : GuidedCandidates(known)) {
      if (indices.count(pair.first) + indices.count(pair.second) == 1) pairs.push_back(pair);
    }
    if (pairs.empty()) return 0;
    const PairInlierMatches matches = MatchGuidedPairs(model_, pairs, KeypointPoints(), features, options_, threads_,
                                                       summary);
    // (model index, keypoint) -> the triangulated track its agreeing observation belongs to.
    const auto key = [](uint32_t image, uint32_t keypoint) { return (uint64_t{image} << 32) | keypoint; };
    std::unordered_map<uint64_t, uint32_t> track_of;
    for (uint32_t t = 0; t < tracks_.size(); ++t) {
      if (!tracks_[t].triangulated) continue;
      for (size_t e = 0; e < tracks_[t].image.size(); ++e) {
        if (tracks_[t].inlier[e]) track_of.emplace(key(tracks_[t].image[e], tracks_[t].keypoint[e]), t);
      }
    }
    std::unordered_map<image_t, uint32_t> index_of;
    for (uint32_t i = 0; i < model_.image_ids.size(); ++i) index_of.emplace(model_.image_ids[i], i);
    size_t added = 0;
    for (const auto& [pair_key, list] : matches) {
      const uint32_t a = index_of.at(static_cast<image_t>(pair_key >> 32));
      const uint32_t b = index_of.at(static_cast<image_t>(pair_key & 0xffffffffu));
      const bool a_placed = indices.count(a) > 0;
      const uint32_t image = a_placed ? a : b, other = a_placed ? b : a;
      const auto pixels = keypoints(model_.image_ids[image]);
      const Camera& camera = model_.cameras[model_.camera_of_image[image]];
      for (const auto& [first, second] : list) {
        const uint32_t keypoint = a_placed ? first : second, other_keypoint = a_placed ? second : first;
        if (keypoint >= pixels.rows() || track_of.count(key(image, keypoint)) > 0) continue;
        const auto it = track_of.find(key(other, other_keypoint));
        if (it == track_of.end()) continue;
        GlobalTrack& track = tracks_[it->second];
        if (std::find(track.image.begin(), track.image.end(), image) != track.image.end()) continue;
        const Eigen::Vector2d pixel = pixels.row(keypoint).cast<double>().transpose();
        if (!pixel.allFinite() ||
            ReprojectionError(camera, model_.poses[image], track.position, pixel) > options_.max_reprojection_px) {
          continue;
        }
        track.image.push_back(image);
        track.keypoint.push_back(keypoint);
        track.pixel.push_back(pixel);
        track.inlier.push_back(1);
        track_of.emplace(key(image, keypoint), it->second);
        ++added;
      }
    }
    return added;
  }

  // Per registered image (model index): the triangulated point of each keypoint that observes one.
  std::vector<std::unordered_map<uint32_t, Eigen::Vector3d>> KeypointPoints() const {
    std::vector<std::unordered_map<uint32_t, Eigen::Vector3d>> result(model_.poses.size());
    for (const GlobalTrack& track : tracks_) {
      if (!track.triangulated) continue;
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (track.inlier[e]) result[track.image[e]].emplace(track.keypoint[e], track.position);
      }
    }
    return result;
  }

  // Pairs of registered images (model indices, the smaller image id first) for pose-guided
  // matching: for each image, the images of its component into which the most of its triangulated
  // points project (in front, inside the image), guided_neighbors at most, each taking at least
  // guided_min_overlap of them (an image without points: the images with the most of their
  // points inside it); pairs in `known` (the graph's) are left out: matching them again
  // under the poses adds matches, but looser ones (odm_seneca, with an earlier candidate scan:
  // ATE 0.162 m with them, 0.157 m without).
  std::vector<std::pair<uint32_t, uint32_t>> GuidedCandidates(const PairInlierMatches& known) const {
    const size_t n = model_.poses.size();
    std::vector<std::vector<uint32_t>> points_of(n);  // triangulated tracks each image observes
    for (uint32_t t = 0; t < tracks_.size(); ++t) {
      if (!tracks_[t].triangulated) continue;
      for (size_t e = 0; e < tracks_[t].image.size(); ++e) {
        if (tracks_[t].inlier[e]) points_of[tracks_[t].image[e]].push_back(t);
      }
    }
    // Which images can see one another's points: j is compared with i only when i's points lie
    // within j's viewing range (the farthest of j's points from its centre), and the overlap is
    // estimated from at most 256 of i's points. The cost then grows with the images that see
    // one another, not with the square of their number, while a wide oblique view still meets
    // the small nadir footprints it covers (a cut to the 60 nearest point centroids would not).
    std::vector<Eigen::Vector3d> centre(n, Eigen::Vector3d::Zero()), camera_centre(n);
    std::vector<double> radius(n, 0.0), range(n, 0.0);
    for (size_t i = 0; i < n; ++i) {
      camera_centre[i] = model_.poses[i].Inverse().translation;
      if (points_of[i].empty()) continue;
      for (uint32_t t : points_of[i]) centre[i] += tracks_[t].position;
      centre[i] /= static_cast<double>(points_of[i].size());
      for (uint32_t t : points_of[i]) {
        radius[i] = std::max(radius[i], (tracks_[t].position - centre[i]).norm());
        range[i] = std::max(range[i], (tracks_[t].position - camera_centre[i]).norm());
      }
    }
    std::vector<std::vector<uint32_t>> sample(n);  // at most 256 of each image's points
    for (size_t i = 0; i < n; ++i) {
      const size_t stride = (points_of[i].size() + 255) / 256;
      for (size_t k = 0; k < points_of[i].size(); k += stride) sample[i].push_back(points_of[i][k]);
    }
    // The fraction of image `from`'s sample that lies in front of image `into` and inside it.
    const auto fraction_inside = [&](size_t from, uint32_t into) {
      const Camera& camera = model_.cameras[model_.camera_of_image[into]];
      // Far outside the field of view, radial distortion folds rays back into the image: those
      // are left out before it is applied.
      const double max_x = 0.75 * camera.width / camera.fx, max_y = 0.75 * camera.height / camera.fy;
      size_t inside = 0;
      for (uint32_t t : sample[from]) {
        const Eigen::Vector3d p = model_.poses[into] * tracks_[t].position;
        if (p.z() <= 0 || std::abs(p.x()) > max_x * p.z() || std::abs(p.y()) > max_y * p.z()) continue;
        const Eigen::Vector2d x = camera.ImgFromCam(p);
        inside += x.x() >= -0.5 && x.y() >= -0.5 && x.x() <= camera.width - 0.5 && x.y() <= camera.height - 0.5;
      }
      return static_cast<double>(inside) / static_cast<double>(sample[from].size());
    };
    std::vector<std::vector<uint32_t>> chosen(n);
    ParallelFor(n, threads_, [&](size_t i) {
      std::vector<std::pair<double, uint32_t>> overlap;
      for (uint32_t j = 0; j < n; ++j) {
        if (j == i || points_of[j].empty() || model_.components[j] != model_.components[i]) continue;
        // An image without points (a rescue chunk placed it, no graph pair reached it) is
        // compared the other way round: how much of j's points it sees.
        const bool seen_from_j = points_of[i].empty();
        if (!seen_from_j && (camera_centre[j] - centre[i]).norm() > radius[i] + range[j]) continue;
        const double fraction = seen_from_j ? fraction_inside(j, static_cast<uint32_t>(i)) : fraction_inside(i, j);
        if (fraction >= options_.guided_min_overlap) overlap.emplace_back(-fraction, j);
      }
      std::sort(overlap.begin(), overlap.end());
      if (overlap.size() > static_cast<size_t>(options_.guided_neighbors)) overlap.resize(options_.guided_neighbors);
      for (const auto& [fraction, j] : overlap) chosen[i].push_back(j);
    });
    std::set<std::pair<uint32_t, uint32_t>> pairs;
    for (uint32_t i = 0; i < n; ++i) {
      for (uint32_t j : chosen[i]) {
        const bool ordered = model_.image_ids[i] < model_.image_ids[j];
        const uint32_t a = ordered ? i : j, b = ordered ? j : i;
        if (known.count((uint64_t{model_.image_ids[a]} << 32) | model_.image_ids[b]) == 0) pairs.emplace(a, b);
      }
    }
    return {pairs.begin(), pairs.end()};
  }

  // The share of the triangulated tracks' agreeing observations whose error exceeds
  // kOutlierMedianRatio times their median error (0 without observations).
  double OutlierShare() const {
    // Each track's errors at its offset in one array (`large`: 3.7M observations).
    std::vector<size_t> offset(tracks_.size() + 1, 0);
    for (size_t t = 0; t < tracks_.size(); ++t) {
      size_t count = 0;
      if (tracks_[t].triangulated) {
        for (uint8_t inlier : tracks_[t].inlier) count += inlier;
      }
      offset[t + 1] = offset[t] + count;
    }
    if (offset.back() == 0) return 0;
    std::vector<float> errors(offset.back());
    ParallelFor(tracks_.size(), threads_, [&](size_t t) {
      const GlobalTrack& track = tracks_[t];
      if (!track.triangulated) return;
      size_t k = offset[t];
      for (size_t e = 0; e < track.image.size(); ++e) {
        if (track.inlier[e]) errors[k++] = static_cast<float>(Error(track, e));
      }
    });
    const size_t mid = errors.size() / 2;
    std::nth_element(errors.begin(), errors.begin() + static_cast<std::ptrdiff_t>(mid), errors.end());
    const double limit = kOutlierMedianRatio * errors[mid];
    size_t beyond = 0;
    for (float error : errors) beyond += error > limit ? 1 : 0;
    return static_cast<double>(beyond) / static_cast<double>(errors.size());
  }

 private:
  bool RegisterLeftover(const ImageCollection& images, const PairInlierMatches& matches, const KeypointSource& keypoints,
                        const FeatureAccess& features, image_t image_id,
                        const std::vector<std::pair<uint64_t, bool>>& pairs,
                        const std::unordered_map<uint64_t, uint32_t>& track_of, std::string* reason,
                        bool* by_gps, size_t* spatial_pairs, size_t to_beat = 0) {
    Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> points;
    try {
      points = keypoints(image_id);
    } catch (const std::exception& error) {
      *reason = fmt::format("its keypoints cannot be read ({})", error.what());
      return false;
    }
    // 2-D / 3-D correspondences: one per keypoint and per track.
    std::vector<uint32_t> corr_track, corr_keypoint;
    std::unordered_map<uint32_t, size_t> per_partner;
    std::unordered_map<uint32_t, bool> keypoint_used, track_used;
    const auto add = [&](uint32_t partner, uint32_t mine, uint32_t theirs) {
      G3AR_CHECK_ARG(mine < points.rows(), "refine: image {} has {} keypoints, a match names keypoint {}", image_id,
                     points.rows(), mine);
      const auto it = track_of.find((uint64_t{partner} << 32) | theirs);
      if (it == track_of.end() || !points.row(mine).allFinite()) return;
      if (!keypoint_used.emplace(mine, true).second || !track_used.emplace(it->second, true).second) return;
      corr_track.push_back(it->second);
      corr_keypoint.push_back(mine);
      ++per_partner[partner];
    };
    std::set<uint32_t> verified_partners;
    for (const auto& [key, first] : pairs) {
      const auto other = static_cast<image_t>(first ? (key & 0xffffffffu) : (key >> 32));
      const uint32_t partner = IndexOf(other);
      verified_partners.insert(partner);
      for (const auto& [k1, k2] : matches.at(key)) add(partner, first ? k1 : k2, first ? k2 : k1);
    }
    const auto min_points = static_cast<size_t>(options_.min_registration_inliers);
    // Its GPS position, where a georeferenced component gives the frame: fewer points may do.
    const auto gps = priors_.positions.find(image_id);
    const bool has_gps = options_.min_gps_registration_inliers > 0 && !priors_.components.empty() &&
                         gps != priors_.positions.end() && gps->second.allFinite();
    const size_t min_accepted =
        has_gps ? std::min(min_points, static_cast<size_t>(options_.min_gps_registration_inliers)) : min_points;
    const size_t verified = corr_track.size();
    // The near images' matches: first when the verified ones reach too few points, else when
    // those give no pose (a pair the graph verified can still hold mostly wrong matches).
    std::string spatial;
    bool spatial_tried = false;
    const auto match_near = [&]() {
      spatial_tried = true;
      if (features) spatial = MatchLeftoverSpatially(images, features, image_id, verified_partners, add, spatial_pairs);
    };
    if (verified < min_points && features) match_near();
    std::optional<Rigid3d> pose;
    std::vector<size_t> inliers;
    std::map<uint32_t, size_t> votes;
    uint32_t camera = 0;
    std::string gps_note;
    double gps_distance = 0;
    // The component most of the pose's inliers lie in.
    const auto joined = [&votes]() {
      return std::max_element(votes.begin(), votes.end(), [](const auto& a, const auto& b) {
               return a.second < b.second;
             })->first;
    };
    while (true) {
      if (corr_track.size() < min_accepted) {
        *reason = fmt::format("{} of its verified matches reach triangulated points{}, {} needed", verified,
                              spatial.empty() ? std::string() : ", " + spatial, min_accepted);
        return false;
      }
      const uint32_t partner = std::max_element(per_partner.begin(), per_partner.end(),
                                                [](const auto& a, const auto& b) { return a.second < b.second; })
                                   ->first;
      camera = model_.camera_of_image[partner];
      const CameraKey& key = model_.camera_keys[camera];
      const IntrinsicsPrior& prior = images.Image(image_id).intrinsics;
      if (std::get<2>(key) != prior.focal_mm.value_or(-1) || std::get<3>(key) != prior.focal_35mm.value_or(-1)) {
        *reason = "its lens priors match no registered camera";
        return false;
      }
      const Camera& intrinsics = model_.cameras[camera];
      std::vector<Eigen::Vector3d> world;
      std::vector<Eigen::Vector2d> rays;
      for (size_t m = 0; m < corr_track.size(); ++m) {
        world.push_back(tracks_[corr_track[m]].position);
        rays.push_back(intrinsics.CamFromImg(points.row(corr_keypoint[m]).cast<double>().transpose()));
      }
      AbsolutePoseOptions pnp;
      pnp.max_error = options_.max_reprojection_px / intrinsics.fx;
      pnp.min_inliers = min_accepted;
      pose = EstimateAbsolutePose(world, rays, pnp);
      // The inliers, and the component most of them lie in.
      inliers.clear();
      votes.clear();
      if (pose) {
        for (size_t m = 0; m < corr_track.size(); ++m) {
          const Eigen::Vector2d pixel = points.row(corr_keypoint[m]).cast<double>().transpose();
          if (ReprojectionError(intrinsics, *pose, world[m], pixel) <= options_.max_reprojection_px) {
            inliers.push_back(m);
            ++votes[tracks_[corr_track[m]].component];
          }
        }
      }
      const bool quarter = inliers.size() >= 0.25 * static_cast<double>(corr_track.size());
      bool agreed = pose && inliers.size() >= min_points && quarter;
      gps_note.clear();
      // GPS vouches for a pose with fewer points, or with enough of them but under a quarter of
      // the correspondences (the near images' matches, unverified, bring many wrong ones).
      if (pose && !agreed && has_gps && inliers.size() >= min_accepted && (quarter || inliers.size() >= min_points)) {
        const std::optional<double> allowed = GpsRadius(joined());
        if (allowed) {
          gps_distance = (pose->Inverse().translation - gps->second).norm();
          agreed = gps_distance <= *allowed;
          *by_gps = agreed;
          if (!agreed) gps_note = fmt::format(", {:.1f} m from its GPS position ({:.1f} m allowed)", gps_distance, *allowed);
        }
      }
      if (agreed && inliers.size() <= to_beat) {
        *reason = fmt::format("the pose PnP finds agrees with {} of {} correspondences, its own with {} observations",
                              inliers.size(), corr_track.size(), to_beat);
        return false;
      }
      if (agreed) break;
      if (!spatial_tried && features) {
        match_near();
        continue;
      }
      const std::string near = spatial.empty() ? std::string() : " (" + spatial + ")";
      *reason = pose ? fmt::format("its pose agrees with {} of {} correspondences{}{}", inliers.size(),
                                   corr_track.size(), gps_note, near)
                     : fmt::format("PnP found no pose with {} of its {} correspondences{}", min_accepted,
                                   corr_track.size(), near);
      return false;
    }
    const uint32_t component = joined();
    auto index = static_cast<uint32_t>(model_.image_ids.size());
    if (const uint32_t existing = IndexOf(image_id); existing < model_.image_ids.size()) {
      // Placed again: in the component the merge put it in, its few old observations replaced.
      if (model_.components[existing] != component) {
        *reason = fmt::format("its pose from {} points joins another component than the merge's", inliers.size());
        return false;
      }
      for (GlobalTrack& track : tracks_) {
        for (size_t e = track.image.size(); e-- > 0;) {
          if (track.image[e] != existing) continue;
          track.image.erase(track.image.begin() + static_cast<std::ptrdiff_t>(e));
          track.keypoint.erase(track.keypoint.begin() + static_cast<std::ptrdiff_t>(e));
          track.pixel.erase(track.pixel.begin() + static_cast<std::ptrdiff_t>(e));
          track.inlier.erase(track.inlier.begin() + static_cast<std::ptrdiff_t>(e));
        }
      }
      index = existing;
      model_.camera_of_image[index] = camera;
      model_.poses[index] = *pose;
    } else {
      model_.image_ids.push_back(image_id);
      model_.components.push_back(component);
      model_.camera_of_image.push_back(camera);
      model_.poses.push_back(*pose);
    }
    for (size_t m : inliers) {
      GlobalTrack& track = tracks_[corr_track[m]];
      if (track.component != component) continue;
      track.image.push_back(index);
      track.keypoint.push_back(corr_keypoint[m]);
      track.pixel.push_back(points.row(corr_keypoint[m]).cast<double>().transpose());
      track.inlier.push_back(1);
    }
    LogInfo("refine: image {} placed by PnP from {} of {} correspondences{}", images.Label(image_id), inliers.size(),
            corr_track.size(), *by_gps ? fmt::format(", {:.2f} m from its GPS position", gps_distance) : std::string());
    return true;
  }

  // How far a centre placed with few points may lie from its GPS position in `component`: 3
  // times the median distance between that component's registered centres and their GPS
  // positions (the GPS noise and the georeferencing's error), at least 1 m; none when the
  // component is not in the priors' frame or fewer than three of its images have one.
  std::optional<double> GpsRadius(uint32_t component) const {
    if (std::find(priors_.components.begin(), priors_.components.end(), component) == priors_.components.end()) {
      return std::nullopt;
    }
    std::vector<double> distances;
    for (size_t i = 0; i < model_.image_ids.size(); ++i) {
      if (model_.components[i] != component) continue;
      const auto it = priors_.positions.find(model_.image_ids[i]);
      if (it == priors_.positions.end() || !it->second.allFinite()) continue;
      distances.push_back((model_.poses[i].Inverse().translation - it->second).norm());
    }
    if (distances.size() < 3) return std::nullopt;
    return std::max(1.0, 3.0 * Median(distances));
  }

  uint32_t IndexOf(image_t image_id) const {
    return static_cast<uint32_t>(std::find(model_.image_ids.begin(), model_.image_ids.end(), image_id) -
                                 model_.image_ids.begin());
  }

  // A leftover's registered partners without a verified pair: the leftover_partners nearest by
  // GPS (both positions from the priors), else by capture order in its flight.
  std::vector<uint32_t> SpatialPartners(const ImageCollection& images, image_t image_id,
                                        const std::set<uint32_t>& exclude) const {
    std::vector<std::pair<double, uint32_t>> ranked;
    const auto gps = priors_.positions.find(image_id);
    const ImageInfo& info = images.Image(image_id);
    for (uint32_t i = 0; i < model_.image_ids.size(); ++i) {
      if (exclude.count(i) > 0 || weak_.count(i) > 0 || model_.image_ids[i] == image_id) continue;
      if (gps != priors_.positions.end() && gps->second.allFinite()) {
        const auto other = priors_.positions.find(model_.image_ids[i]);
        if (other != priors_.positions.end() && other->second.allFinite()) {
          ranked.emplace_back((other->second - gps->second).norm(), i);
        }
      } else {
        const ImageInfo& other = images.Image(model_.image_ids[i]);
        if (other.sequence_id == info.sequence_id) ranked.emplace_back(std::abs(other.frame - info.frame), i);
      }
    }
    const auto count = std::min(ranked.size(), static_cast<size_t>(options_.leftover_partners));
    std::partial_sort(ranked.begin(), ranked.begin() + static_cast<std::ptrdiff_t>(count), ranked.end());
    std::vector<uint32_t> partners;
    for (size_t k = 0; k < count; ++k) partners.push_back(ranked[k].second);
    return partners;
  }

  // Matches a leftover with its spatial partners (the matcher's ratio and mutual tests; PnP
  // verifies) and passes each match to `add`; says what it found.
  template <typename Add>
  std::string MatchLeftoverSpatially(const ImageCollection& images, const FeatureAccess& features, image_t image_id,
                                     const std::set<uint32_t>& verified_partners, const Add& add,
                                     size_t* spatial_pairs) {
    const std::vector<uint32_t> partners = SpatialPartners(images, image_id, verified_partners);
    if (partners.empty()) return "no registered image near it to match with";
    ImageFeatures mine;
    try {
      mine = features.features(image_id);
    } catch (const std::exception& error) {
      return fmt::format("its features cannot be read ({})", error.what());
    }
    size_t matched = 0, unreadable = 0;
    for (uint32_t partner : partners) {
      ImageFeatures theirs;
      try {
        theirs = features.features(model_.image_ids[partner]);
      } catch (const std::exception&) {
        ++unreadable;
        continue;
      }
      std::vector<FeatureMatch> list;
      try {
        list = features.matcher->Match(mine, theirs);
      } catch (const std::exception&) {
        ++unreadable;  // the matcher refused the pair: as a partner whose features cannot be used
        continue;
      }
      ++*spatial_pairs;
      matched += list.size();
      for (const FeatureMatch& match : list) add(partner, match.index1, match.index2);
    }
    return fmt::format("{} matches with {} images near it{}", matched, partners.size() - unreadable,
                       unreadable > 0 ? fmt::format(" ({} unreadable)", unreadable) : std::string());
  }

  double Error(const GlobalTrack& track, size_t e) const {
    const uint32_t i = track.image[e];
    return ReprojectionError(model_.cameras[model_.camera_of_image[i]], model_.poses[i], track.position,
                             track.pixel[e]);
  }

  // Each component's gauge: its position priors, else its best-observed image's pose held and,
  // for the scale, one coordinate of the pose of the image farthest from it (the largest such
  // component) or that whole pose (the others; BundleAdjustmentGauge holds one scale image).
  BundleAdjustmentGauge Gauge(const std::vector<size_t>& per_image) const {
    BundleAdjustmentGauge gauge;
    std::map<uint32_t, std::vector<uint32_t>> by_component;
    for (size_t i = 0; i < per_image.size(); ++i) {
      if (per_image[i] > 0 && prior_components_.count(model_.components[i]) == 0) {
        by_component[model_.components[i]].push_back(static_cast<uint32_t>(i));
      }
    }
    size_t largest = 0;
    for (const auto& [component, members] : by_component) largest = std::max(largest, members.size());
    bool scale_taken = false;
    for (const auto& [component, members] : by_component) {
      const uint32_t anchor = *std::max_element(members.begin(), members.end(), [&](uint32_t a, uint32_t b) {
        return per_image[a] < per_image[b];
      });
      gauge.constant_poses.push_back(anchor);
      if (members.size() < 2) continue;
      const Eigen::Vector3d center = model_.poses[anchor].Inverse().translation;
      const uint32_t far = *std::max_element(members.begin(), members.end(), [&](uint32_t a, uint32_t b) {
        return (model_.poses[a].Inverse().translation - center).squaredNorm() <
               (model_.poses[b].Inverse().translation - center).squaredNorm();
      });
      if (!scale_taken && members.size() == largest) {
        gauge.scale_image = static_cast<int>(far);
        scale_taken = true;
      } else {
        gauge.constant_poses.push_back(far);
      }
    }
    return gauge;
  }

  Model model_;
  std::vector<GlobalTrack> tracks_;
  const RefineOptions& options_;
  int threads_;
  const PositionPriors& priors_;
  std::set<uint32_t> prior_components_;
  std::set<uint32_t> weak_;  // while RegisterLeftovers runs: registered images placed again
};

// Keypoints without distortion: pixels of the camera's pinhole part (focal and principal point).
Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> Undistorted(
    const Camera& camera, const Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor>& pixels) {
  Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> result(pixels.rows(), 2);
  for (Eigen::Index k = 0; k < pixels.rows(); ++k) {
    const Eigen::Vector2d ray = camera.CamFromImg(pixels.row(k).cast<double>().transpose());
    result.row(k) << static_cast<float>(camera.fx * ray.x() + camera.cx),
        static_cast<float>(camera.fy * ray.y() + camera.cy);
  }
  return result;
}

// Pose-guided matching of `pairs` (model indices, first image's id the smaller): F from the
// model's poses between undistorted keypoints. A match whose keypoint observes a triangulated
// point (`points`) must see that point within guided_max_reprojection_px in the other image; the
// others (with guided_new_tracks only) must be as alike as nine in ten of those (the graph
// stage's guided distance quantile), so that a keypoint whose partner was not detected does not
// pair with whatever lies on its epipolar line and join two tracks. Pairs with enough matches are
// returned keyed as PairInlierMatches; an image whose features cannot be read leaves its pairs out.
PairInlierMatches MatchGuidedPairs(const Model& model, const std::vector<std::pair<uint32_t, uint32_t>>& pairs,
                                   const std::vector<std::unordered_map<uint32_t, Eigen::Vector3d>>& points,
                                   const FeatureAccess& access, const RefineOptions& options, int threads,
                                   GuidedMatchingSummary* summary) {
  // Grouped by first image, so that each is read once per group.
  std::map<uint32_t, std::vector<uint32_t>> by_first;
  for (const auto& [a, b] : pairs) by_first[a].push_back(b);
  const std::vector<std::pair<uint32_t, std::vector<uint32_t>>> groups(by_first.begin(), by_first.end());
  std::vector<std::vector<std::pair<uint64_t, std::vector<std::pair<uint32_t, uint32_t>>>>> found(groups.size());
  std::vector<std::set<uint32_t>> unreadable(groups.size());
  // Pairs the matcher threw on (a learned matcher refusing keypoints, say): left out, the first
  // error kept for the log; one pair's failure never ends the refinement.
  std::vector<size_t> matcher_errors(groups.size(), 0);
  std::vector<std::string> first_error(groups.size());
  using Pixels = Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor>;
  // The features with undistorted keypoints, and the keypoints as they were.
  // false (the image noted in `failed`) when the features cannot be read.
  const auto load = [&](uint32_t i, ImageFeatures* features, Pixels* pixels, std::set<uint32_t>* failed) {
    try {
      *features = access.features(model.image_ids[i]);
    } catch (const std::exception&) {
      failed->insert(i);
      return false;
    }
    *pixels = features->keypoints;
    features->keypoints = Undistorted(model.cameras[model.camera_of_image[i]], *pixels);
    return true;
  };
  ParallelFor(groups.size(), threads, [&](size_t g) {
    const uint32_t a = groups[g].first;
    ImageFeatures first;
    Pixels first_pixels;
    if (!load(a, &first, &first_pixels, &unreadable[g])) return;
    const Camera& camera_a = model.cameras[model.camera_of_image[a]];
    for (uint32_t b : groups[g].second) {
      ImageFeatures second;
      Pixels second_pixels;
      if (!load(b, &second, &second_pixels, &unreadable[g])) continue;
      const Camera& camera_b = model.cameras[model.camera_of_image[b]];
      const Rigid3d b_from_a = model.poses[b] * model.poses[a].Inverse();
      const Eigen::Vector3d& t = b_from_a.translation;
      Eigen::Matrix3d cross;
      cross << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
      const Eigen::Matrix3d E = cross * b_from_a.rotation.toRotationMatrix();
      GuidedMatchingPrior prior;
      prior.F = camera_b.K().inverse().transpose() * E * camera_a.K().inverse();
      prior.max_epipolar_error = options.guided_max_epipolar_px;
      std::vector<FeatureMatch> matches;
      try {
        matches = access.matcher->MatchGuided(first, second, prior);
      } catch (const std::exception& error) {
        if (matcher_errors[g]++ == 0) {
          first_error[g] = fmt::format("{} - {}: {}", model.image_ids[a], model.image_ids[b], error.what());
        }
        continue;
      }
      // The matches the points vouch for, and how alike their descriptors are.
      std::vector<std::pair<uint32_t, uint32_t>> list;
      std::vector<float> distances;
      std::vector<const FeatureMatch*> unanchored;
      const auto sees = [&](uint32_t image, uint32_t keypoint, uint32_t other, const Eigen::Vector2f& pixel,
                            bool* anchored) {
        const auto it = points[image].find(keypoint);
        if (it == points[image].end()) return true;
        *anchored = true;
        return ReprojectionError(model.cameras[model.camera_of_image[other]], model.poses[other], it->second,
                                 pixel.cast<double>()) <= options.guided_max_reprojection_px;
      };
      for (const FeatureMatch& m : matches) {
        bool anchored = false;
        const bool agrees = sees(a, m.index1, b, second_pixels.row(m.index2).transpose(), &anchored) &&
                            sees(b, m.index2, a, first_pixels.row(m.index1).transpose(), &anchored);
        if (!anchored) {
          unanchored.push_back(&m);
        } else if (agrees) {
          list.emplace_back(m.index1, m.index2);
          distances.push_back(m.distance);
        }
      }
      if (options.guided_new_tracks && distances.size() >= 10) {
        const size_t q = (distances.size() - 1) * 9 / 10;
        std::nth_element(distances.begin(), distances.begin() + static_cast<std::ptrdiff_t>(q), distances.end());
        for (const FeatureMatch* m : unanchored) {
          if (m->distance <= distances[q]) list.emplace_back(m->index1, m->index2);
        }
      }
      if (list.size() < static_cast<size_t>(options.guided_min_matches)) continue;
      std::sort(list.begin(), list.end());
      found[g].emplace_back((uint64_t{model.image_ids[a]} << 32) | model.image_ids[b], std::move(list));
    }
  });
  PairInlierMatches result;
  std::set<uint32_t> failed;
  std::string error;
  size_t failed_pairs = 0;
  for (size_t g = 0; g < groups.size(); ++g) {
    failed.insert(unreadable[g].begin(), unreadable[g].end());
    failed_pairs += matcher_errors[g];
    if (error.empty()) error = first_error[g];
    for (auto& [key, list] : found[g]) {
      result.emplace(key, std::move(list));
    }
  }
  summary->candidate_pairs += pairs.size();
  summary->matched_pairs += result.size();
  summary->failed_images += failed.size();
  summary->failed_pairs += failed_pairs;
  if (failed_pairs > 0) {
    LogWarning("refine: guided matching failed on {} pair(s), left out (first: images {})", failed_pairs, error);
  }
  return result;
}

// The backbone's dense points were predicted in the merged cameras' frames; after the refinement
// each follows the camera it came from (Reconstruction::point_image): it keeps its pixel and its
// depth in that camera, the pixel seen through the refined intrinsics (a focal length 1% off
// moves a point at the edge of a 70-degree view by 0.7% of its depth) and the depth scaled by
// its component's change of scale (the spread of the camera centres), so the cloud stays where
// the refined cameras see it. Points of images not in `merged` stay.
// Returns how many points moved.
size_t CarryDensePoints(Reconstruction* reconstruction,
                        const std::unordered_map<image_t, std::pair<Rigid3d, Camera>>& merged) {
  if (reconstruction->point_image.size() != reconstruction->NumPoints()) return 0;
  std::map<uint32_t, std::pair<std::vector<Eigen::Vector3d>, std::vector<Eigen::Vector3d>>> centres;
  std::unordered_map<image_t, const RegisteredImage*> refined;
  for (const RegisteredImage& image : reconstruction->images) {
    const auto it = merged.find(image.image_id);
    if (it == merged.end()) continue;
    refined.emplace(image.image_id, &image);
    centres[image.component].first.push_back(it->second.first.Inverse().translation);
    centres[image.component].second.push_back(image.ProjectionCenter());
  }
  const auto spread = [](const std::vector<Eigen::Vector3d>& points) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& p : points) mean += p / static_cast<double>(points.size());
    double sum = 0;
    for (const Eigen::Vector3d& p : points) sum += (p - mean).squaredNorm();
    return std::sqrt(sum);
  };
  std::map<uint32_t, double> scale;
  for (const auto& [component, pair] : centres) {
    const double before = spread(pair.first), after = spread(pair.second);
    scale[component] = before > 0 && after > 0 && std::isfinite(after / before) ? after / before : 1.0;
  }
  size_t moved = 0;
  for (size_t k = 0; k < reconstruction->NumPoints(); ++k) {
    const auto it = refined.find(reconstruction->point_image[k]);
    if (it == refined.end()) continue;
    const RegisteredImage& image = *it->second;
    const auto& [pose, camera] = merged.at(image.image_id);
    Eigen::Vector3d in_camera =
        pose * reconstruction->points.row(static_cast<Eigen::Index>(k)).transpose().cast<double>();
    // Its pixel under the merged camera, seen through the refined one at the same depth.
    if (in_camera.z() > 0) {
      const Eigen::Vector2d ray = image.camera.CamFromImg(camera.ImgFromCam(in_camera));
      if (ray.allFinite()) in_camera = in_camera.z() * ray.homogeneous();
    }
    const Eigen::Vector3d world = image.cam_from_world.Inverse() * (scale.at(image.component) * in_camera);
    if (!world.allFinite()) continue;
    reconstruction->points.row(static_cast<Eigen::Index>(k)) = world.cast<float>().transpose();
    ++moved;
  }
  return moved;
}

}  // namespace

const char* RefineModeName(RefineMode mode) {
  switch (mode) {
    case RefineMode::kNone:
      return "none";
    case RefineMode::kBundleAdjustment:
      return "ba";
  }
  return "?";
}

RefineMode RefineModeFromName(const std::string& name) {
  for (RefineMode mode : {RefineMode::kNone, RefineMode::kBundleAdjustment}) {
    if (name == RefineModeName(mode)) return mode;
  }
  G3AR_THROW_ARG("unknown refinement '{}' (none | ba)", name);
}

void RefineOptions::Check() const {
  G3AR_CHECK_ARG(mode == RefineMode::kNone || mode == RefineMode::kBundleAdjustment, "unknown refinement mode {}",
                 static_cast<int>(mode));
  G3AR_CHECK_ARG(rounds > 0, "refine.rounds must be positive, got {}", rounds);
  G3AR_CHECK_ARG(!refine_k2 || refine_distortion, "refine.refine_k2 needs refine_distortion (k2 with k1: RADIAL)");
  G3AR_CHECK_ARG(prior_sigma_horizontal_m > 0 && std::isfinite(prior_sigma_horizontal_m) &&
                     prior_sigma_vertical_m > 0 && std::isfinite(prior_sigma_vertical_m),
                 "refine.prior_sigma_horizontal_m / prior_sigma_vertical_m must be positive, got {} / {}",
                 prior_sigma_horizontal_m, prior_sigma_vertical_m);
  G3AR_CHECK_ARG(min_registration_inliers >= 4, "refine.min_registration_inliers must be >= 4, got {}",
                 min_registration_inliers);
  G3AR_CHECK_ARG(min_gps_registration_inliers == 0 || min_gps_registration_inliers >= 4,
                 "refine.min_gps_registration_inliers must be 0 (off) or >= 4, got {}", min_gps_registration_inliers);
  G3AR_CHECK_ARG(leftover_partners >= 0, "refine.leftover_partners must be >= 0, got {}", leftover_partners);
  G3AR_CHECK_ARG(leftover_neighbors >= -1, "refine.leftover_neighbors must be >= -1 (-1: the whole model), got {}",
                 leftover_neighbors);
  G3AR_CHECK_ARG(min_image_inlier_ratio >= 0 && min_image_inlier_ratio <= 1,
                 "refine.min_image_inlier_ratio must be in [0, 1], got {}", min_image_inlier_ratio);
  G3AR_CHECK_ARG(max_iterations > 0, "refine.max_iterations must be positive, got {}", max_iterations);
  G3AR_CHECK_ARG(first_round_iterations >= 0, "refine.first_round_iterations must be >= 0 (0: max_iterations), got {}",
                 first_round_iterations);
  G3AR_CHECK_ARG(min_image_observations >= 0, "refine.min_image_observations must be >= 0, got {}",
                 min_image_observations);
  G3AR_CHECK_ARG(function_tolerance > 0, "refine.function_tolerance must be positive, got {}", function_tolerance);
  G3AR_CHECK_ARG(max_linear_solver_iterations > 0, "refine.max_linear_solver_iterations must be positive, got {}",
                 max_linear_solver_iterations);
  G3AR_CHECK_ARG(max_consecutive_invalid_steps > 0, "refine.max_consecutive_invalid_steps must be positive, got {}",
                 max_consecutive_invalid_steps);
  G3AR_CHECK_ARG(track_selection_cell_px >= 0, "refine.track_selection_cell_px must be >= 0 (0: every track), got {}",
                 track_selection_cell_px);
  G3AR_CHECK_ARG(polish_iterations >= 0, "refine.polish_iterations must be >= 0 (0: max_iterations), got {}",
                 polish_iterations);
  G3AR_CHECK_ARG(polish_selection_min_observations >= 0,
                 "refine.polish_selection_min_observations must be >= 0 (0: off), got {}",
                 polish_selection_min_observations);
  G3AR_CHECK_ARG(track_selection_rounds >= -1,
                 "refine.track_selection_rounds must be >= -1 (-1: every round), got {}", track_selection_rounds);
  G3AR_CHECK_ARG(track_selection_min_observations >= 0,
                 "refine.track_selection_min_observations must be >= 0, got {}", track_selection_min_observations);
  G3AR_CHECK_ARG(track_selection_min_per_image >= 0, "refine.track_selection_min_per_image must be >= 0, got {}",
                 track_selection_min_per_image);
  G3AR_CHECK_ARG(loss_scale_px >= 0 && std::isfinite(loss_scale_px), "refine.loss_scale_px must be >= 0, got {}",
                 loss_scale_px);
  G3AR_CHECK_ARG(robust_rounds >= -1, "refine.robust_rounds must be >= -1 (-1: every round), got {}", robust_rounds);
  G3AR_CHECK_ARG(squared_loss_max_outlier_share >= 0 && squared_loss_max_outlier_share <= 1,
                 "refine.squared_loss_max_outlier_share must be in [0, 1] (0: off), got {}",
                 squared_loss_max_outlier_share);
  G3AR_CHECK_ARG(max_reprojection_px > 0 && std::isfinite(max_reprojection_px),
                 "refine.max_reprojection_px must be positive, got {}", max_reprojection_px);
  G3AR_CHECK_ARG(guided_neighbors >= 1 && guided_min_matches >= 1,
                 "refine.guided_neighbors and guided_min_matches must be positive, got {} / {}", guided_neighbors,
                 guided_min_matches);
  G3AR_CHECK_ARG(guided_min_overlap >= 0 && guided_min_overlap <= 1, "refine.guided_min_overlap must be in [0, 1], got {}",
                 guided_min_overlap);
  G3AR_CHECK_ARG(guided_max_epipolar_px > 0 && std::isfinite(guided_max_epipolar_px),
                 "refine.guided_max_epipolar_px must be positive, got {}", guided_max_epipolar_px);
  G3AR_CHECK_ARG(guided_max_reprojection_px > 0 && std::isfinite(guided_max_reprojection_px),
                 "refine.guided_max_reprojection_px must be positive, got {}", guided_max_reprojection_px);
  triangulation.Check();
}

RefineSummary RefineReconstruction(Reconstruction* reconstruction, const ImageCollection& images,
                                   const PairInlierMatches& matches, const KeypointSource& keypoints,
                                   const RefineOptions& options, const PositionPriors& priors,
                                   const FeatureAccess& features) {
  options.Check();
  G3AR_CHECK_ARG(reconstruction != nullptr, "refine: no reconstruction");
  const auto start = std::chrono::steady_clock::now();
  RefineSummary summary;
  if (options.mode == RefineMode::kNone || reconstruction->images.empty()) {
    summary.message = options.mode == RefineMode::kNone ? "refinement off" : "no registered images";
    return summary;
  }
  // A merged image whose pose or camera is not finite cannot be adjusted: it leaves the model here
  // and is placed again with the images no chunk placed (register_leftovers), else reported; if
  // the refinement is rejected it returns as the merge left it.
  std::vector<RegisteredImage> nonfinite_images;
  {
    const auto finite = [](const RegisteredImage& image) {
      const Camera& c = image.camera;
      return image.cam_from_world.translation.allFinite() && image.cam_from_world.rotation.coeffs().allFinite() &&
             std::isfinite(c.fx) && std::isfinite(c.fy) && std::isfinite(c.cx) && std::isfinite(c.cy) &&
             std::isfinite(c.k1) && std::isfinite(c.k2) && c.fx > 0 && c.fy > 0;
    };
    std::vector<RegisteredImage> kept;
    for (RegisteredImage& image : reconstruction->images) {
      if (finite(image)) {
        kept.push_back(std::move(image));
        continue;
      }
      summary.message += fmt::format("image {}: its merged pose or camera is not finite, so it was left out of the "
                                     "adjustment and placed again as a leftover; ",
                                     image.image_id);
      LogWarning("refine: image {} has a non-finite merged pose or camera; it is placed again as a leftover",
                 images.Label(image.image_id));
      --reconstruction->components.at(image.component).num_images;
      nonfinite_images.push_back(std::move(image));
    }
    reconstruction->images = std::move(kept);
  }
  const auto restore_nonfinite = [&]() {
    for (RegisteredImage& image : nonfinite_images) {
      ++reconstruction->components.at(image.component).num_images;
      reconstruction->images.push_back(std::move(image));
    }
    nonfinite_images.clear();
    std::sort(reconstruction->images.begin(), reconstruction->images.end(),
              [](const RegisteredImage& a, const RegisteredImage& b) { return a.image_id < b.image_id; });
  };
  if (reconstruction->images.empty()) {
    restore_nonfinite();
    summary.message += "no registered image with a finite pose and camera";
    return summary;
  }
  Model model = GroupCameras(*reconstruction, images, options.share_intrinsics);
  summary.cameras = model.cameras.size();
  std::optional<Refiner> refiner;  // rebuilt when pose-guided matching adds tracks
  refiner.emplace(std::move(model), MakeTracks(*reconstruction, matches, keypoints, &summary), options, priors);
  summary.prior_components.assign(refiner->prior_components().begin(), refiner->prior_components().end());
  summary.triangulated = refiner->Triangulate(true);
  double mean_error = 0;
  size_t observations = 0;
  // What is kept if the adjustment fails: the merged poses with points triangulated from them,
  // taken before the move onto the GPS.
  std::vector<SparsePoint> unrefined_points = refiner->Points(&mean_error, &observations);
  // Each move onto the GPS (here, and after every round) composes into summary.prior_alignments.
  const auto align_to_priors = [&]() {
    for (const auto& [aligned, moved] : refiner->AlignToPriors()) {
      const auto component = aligned;  // a structured binding is not captured before C++20 (Clang)
      const auto it = std::find_if(summary.prior_alignments.begin(), summary.prior_alignments.end(),
                                   [&](const auto& entry) { return entry.first == component; });
      if (it == summary.prior_alignments.end()) {
        summary.prior_alignments.emplace_back(component, moved);
      } else {
        it->second = moved * it->second;
      }
    }
  };
  align_to_priors();
  const double unrefined_error = mean_error;
  const size_t unrefined_observations = observations;
  LogInfo("refine: {} tracks over {} images ({} inconsistent), {} triangulated, {} cameras ({:.1f} s)",
          summary.tracks_in_model, reconstruction->NumImages(), summary.tracks.inconsistent_tracks,
          summary.triangulated, summary.cameras, SecondsSince(start));

  bool selected_before = false;  // a round adjusted selected tracks: the later full ones polish
  // A robust round's residuals had a near-Gaussian tail: the later rounds use the squared loss,
  // but not the leftovers' local round, whose images bring matches that tail did not include
  // (some from descriptor matching alone, for PnP to verify).
  bool squared_after = false;
  // One round: adjust, filter, then (unless it is the last) re-triangulate; false when it diverged.
  // With `local` (model indices), only those poses (leftover_neighbors).
  // With `max_iterations` > 0, that cap.
  const auto round = [&](bool retriangulate, const std::vector<uint32_t>& local = {}, int max_iterations = 0) {
    const auto round_start = std::chrono::steady_clock::now();
    RefineRound result;
    const auto within = [&](int first_rounds) {
      return first_rounds < 0 || static_cast<int>(summary.rounds.size()) < first_rounds;
    };
    // A selecting round, or a polishing one after it (which selects too on the largest problems);
    // SelectTracks() says whether the tracks are enough to select.
    std::optional<size_t> select_above;
    bool hold_intrinsics = false;
    if (within(options.track_selection_rounds)) {
      select_above = static_cast<size_t>(options.track_selection_min_observations);
    } else if (local.empty() && selected_before) {
      if (max_iterations == 0) max_iterations = options.polish_iterations;
      hold_intrinsics = !options.polish_intrinsics;
      if (options.polish_selection_min_observations > 0) {
        select_above = static_cast<size_t>(options.polish_selection_min_observations);
      }
    }
    const bool ok = refiner->Adjust(&result, within(options.robust_rounds) && !(squared_after && local.empty()),
                                    select_above, local, max_iterations, hold_intrinsics);
    selected_before = selected_before || result.points_refined_alone > 0;
    if (ok) {
      // The adjustment leaves the gauge where its damped steps took it; the priors' optimum over
      // it is found again in closed form (a similarity changes no reprojection error).
      align_to_priors();
      refiner->Filter(&result);
      if (result.robust && options.squared_loss_max_outlier_share > 0) {
        result.outlier_share = refiner->OutlierShare();
        squared_after = result.outlier_share <= options.squared_loss_max_outlier_share;
      }
      if (retriangulate) refiner->Triangulate(false);
    }
    result.seconds = SecondsSince(round_start);
    LogInfo("refine: round {}: {} points, {} observations{}, {}{:.3f} -> {:.3f} px in {} iterations, {} observations "
            "and {} points filtered{}{}{}{}{} ({:.1f} s)", summary.rounds.size() + 1, result.points, result.observations,
            result.points_refined_alone > 0
                ? fmt::format(" (selected tracks; {} other points refined alone)", result.points_refined_alone)
                : std::string(),
            result.robust ? "Cauchy loss, " : "squared loss, ", result.initial_rmse_px, result.final_rmse_px,
            result.iterations, result.filtered_observations, result.filtered_points,
            result.outlier_share < 0
                ? std::string()
                : fmt::format(", {:.2f}% of the kept observations beyond {:g}x their median error{}",
                              100 * result.outlier_share, kOutlierMedianRatio,
                              squared_after ? " (a near-Gaussian tail: the squared loss from here)" : ""),
            result.priors > 0 ? fmt::format(", {} centres {:.2f} -> {:.2f} m from their priors", result.priors,
                                            result.initial_prior_rmse_m, result.final_prior_rmse_m)
                              : std::string(),
            result.held_images > 0 ? fmt::format(", {} images held (fewer than {} observations)", result.held_images,
                                                 options.min_image_observations)
                                   : std::string(),
            result.local_images > 0 ? fmt::format(", local: {} images adjusted, the others held", result.local_images)
                                    : std::string(),
            result.stopped_early ? fmt::format("; Ceres stopped ({}), its last accepted step kept", result.solver_message)
                                 : std::string(),
            result.seconds);
    if (result.failed) {
      LogWarning("refine: round {} failed ({}{} invalid steps, {:.3f} -> {:.3f} px): it changed no pose",
                 summary.rounds.size() + 1, result.solver_message.empty() ? "" : result.solver_message + "; ",
                 result.invalid_steps, result.initial_rmse_px, result.final_rmse_px);
    }
    summary.rounds.push_back(result);
    return ok;
  };
  // Pose-guided matching after the first round: the new pairs' matches join the graph's, the
  // tracks are rebuilt over both and triangulated from the adjusted model.
  PairInlierMatches guided_and_graph;
  const PairInlierMatches* all_matches = &matches;
  const auto match_guided = [&]() {
    const auto guided_start = std::chrono::steady_clock::now();
    const std::vector<std::pair<uint32_t, uint32_t>> candidates = refiner->GuidedCandidates(matches);
    PairInlierMatches guided = MatchGuidedPairs(refiner->model(), candidates, refiner->KeypointPoints(), features, options,
                                                ResolveNumThreads(options.num_threads), &summary.guided);
    if (summary.guided.failed_images > 0) {
      summary.message += fmt::format("the features of {} images could not be read for pose-guided matching. ",
                                     summary.guided.failed_images);
    }
    guided_and_graph = matches;
    for (auto& [key, list] : guided) {
      summary.guided.matches += list.size();
      guided_and_graph.emplace(key, std::move(list));
    }
    all_matches = &guided_and_graph;
    Model adjusted = refiner->model();
    const size_t nonfinite = summary.nonfinite_observations;
    refiner.emplace(std::move(adjusted), MakeTracks(*reconstruction, *all_matches, keypoints, &summary), options,
                    priors);
    summary.nonfinite_observations = nonfinite;  // counted again by MakeTracks
    const size_t triangulated = refiner->Triangulate(true);
    summary.guided.seconds = SecondsSince(guided_start);
    LogInfo("refine: pose-guided matching: {} of {} candidate pairs gave {} matches; {} tracks, {} triangulated "
            "({:.1f} s)", summary.guided.matched_pairs, summary.guided.candidate_pairs, summary.guided.matches,
            summary.tracks_in_model, triangulated, summary.guided.seconds);
  };
  const bool guided_matching = options.guided_matching && features && options.rounds >= 2;
  // A failed first round leaves the merged model (`diverged`). A later one changed no pose: the
  // model stays that of the round before it, with the points triangulated from it, and the
  // rounds stop there.
  bool diverged = false;
  for (int r = 0; r < options.rounds; ++r) {
    const bool guided_next = r == 0 && guided_matching;  // triangulates every track itself
    if (!round(r + 1 < options.rounds && !guided_next, {}, guided_next ? options.first_round_iterations : 0)) {
      diverged = r == 0;
      if (r > 0) {
        summary.message += fmt::format("round {} of the adjustment failed: the model after round {} is kept. ", r + 1, r);
      }
      break;
    }
    if (guided_next) match_guided();
  }
  // Images no chunk placed, by PnP on the refined model, then adjusted with it once more.
  if (!diverged && options.register_leftovers) {
    std::vector<image_t> placed, replaced;
    summary.unplaced =
        refiner->RegisterLeftovers(images, *all_matches, keypoints, features, &placed, &summary.gps_checked_images,
                                   &summary.leftover_spatial_pairs, &replaced, &summary.weak_images);
    if (!placed.empty() || !replaced.empty()) {
      std::vector<image_t> moved = placed;
      moved.insert(moved.end(), replaced.begin(), replaced.end());
      if (guided_matching) {
        const auto extend_start = std::chrono::steady_clock::now();
        GuidedMatchingSummary extended;
        const size_t added = refiner->ExtendPlacedTracks(moved, features, keypoints, *all_matches, &extended);
        if (extended.failed_images > 0) {
          summary.message += fmt::format("the features of {} images could not be read for the placed images' "
                                         "pose-guided matching. ", extended.failed_images);
        }
        LogInfo("refine: pose-guided matching of the images PnP placed ({}): {} of {} candidate pairs, {} "
                "observations added to their tracks ({:.1f} s)", moved.size(), extended.matched_pairs,
                extended.candidate_pairs, added, SecondsSince(extend_start));
      }
      const std::vector<uint32_t> local =
          options.leftover_neighbors < 0 ? std::vector<uint32_t>() : refiner->LocalImages(moved, options.leftover_neighbors);
      if (!round(false, local)) {
        summary.message += fmt::format("the round after placing {} images failed: they keep the poses PnP gave "
                                       "them, the other images those of the round before. ",
                                       moved.size());
      }
    }
    summary.registered_images = std::move(placed);
    summary.replaced_images = std::move(replaced);
    // The images fewer than min_image_observations points hold, not placed again, kept their
    // merged poses through the rounds while the images around them moved: they follow those.
    std::vector<image_t> weak;
    for (const auto& entry : summary.weak_images) weak.push_back(entry.first);
    std::vector<Rigid3d> merged_poses;
    std::vector<chunk_t> chunk_of;
    for (const RegisteredImage& image : reconstruction->images) {
      merged_poses.push_back(image.cam_from_world);
      chunk_of.push_back(image.source_chunk);
    }
    const std::vector<double> moved = refiner->FollowNeighbours(weak, merged_poses, chunk_of, kWeakImageNeighbours);
    for (size_t k = 0; k < weak.size(); ++k) {
      const std::string& why = summary.weak_images[k].second;
      if (moved[k] >= 0) {
        // Metres where GPS priors hold the component's gauge, else the model's own unit.
        const auto image = std::find_if(reconstruction->images.begin(), reconstruction->images.end(),
                                        [&](const RegisteredImage& r) { return r.image_id == weak[k]; });
        const bool metres = image != reconstruction->images.end() &&
                            std::find(summary.prior_components.begin(), summary.prior_components.end(),
                                      image->component) != summary.prior_components.end();
        LogWarning("refine: image {}, which fewer than {} points hold and which could not be placed again ({}), moved "
                   "{:.3g} {} with the {} images of its chunk nearest it", images.Label(weak[k]),
                   options.min_image_observations, why, moved[k], metres ? "m" : "model units", kWeakImageNeighbours);
      } else {
        LogWarning("refine: image {} keeps its merged pose, which fewer than {} points hold, and could not be placed "
                   "again: {}", images.Label(weak[k]), options.min_image_observations, why);
      }
    }
  }
  // A non-finite merged image not placed again is reported with the others.
  for (const RegisteredImage& image : nonfinite_images) {
    const image_t id = image.image_id;
    if (std::find(summary.registered_images.begin(), summary.registered_images.end(), id) !=
        summary.registered_images.end()) {
      continue;
    }
    const std::string why = "its merged pose or camera was not finite";
    const auto it = std::find_if(summary.unplaced.begin(), summary.unplaced.end(),
                                 [&](const std::pair<image_t, std::string>& entry) { return entry.first == id; });
    if (it == summary.unplaced.end()) {
      summary.unplaced.emplace_back(id, why);
    } else {
      it->second = why + "; " + it->second;
    }
  }
  if (!summary.rounds.empty()) {
    summary.initial_rmse_px = summary.rounds.front().initial_rmse_px;
    summary.final_rmse_px = summary.rounds.back().final_rmse_px;
  }
  const Model& refined = refiner->model();
  for (const Rigid3d& pose : refined.poses) {
    diverged = diverged || !pose.translation.allFinite() || !pose.rotation.coeffs().allFinite();
  }
  if (diverged) {
    const std::string why = summary.rounds.empty() ? std::string() : summary.rounds.front().solver_message;
    summary.message += fmt::format("the adjustment diverged (solver failure, cost up or non-finite poses{}): the "
                                   "merged model is kept, with points triangulated from it",
                                   why.empty() ? "" : ": " + why);
    LogWarning("refine: {}", summary.message);
    restore_nonfinite();
    reconstruction->sparse_points = std::move(unrefined_points);
    summary.mean_error_px = unrefined_error;
    summary.observations = unrefined_observations;
    summary.registered_images.clear();
    summary.replaced_images.clear();
    summary.gps_checked_images.clear();
  } else {
    std::unordered_map<image_t, std::pair<Rigid3d, Camera>> merged_views;
    for (const RegisteredImage& image : reconstruction->images) {
      merged_views.emplace(image.image_id, std::make_pair(image.cam_from_world, image.camera));
    }
    const size_t merged = reconstruction->images.size();
    for (size_t i = 0; i < refined.poses.size(); ++i) {
      if (i >= merged) {  // placed here: a camera in the merge's convention, no source chunk
        RegisteredImage image;
        image.image_id = refined.image_ids[i];
        image.camera.convention = reconstruction->images.front().camera.convention;
        image.component = refined.components[i];
        reconstruction->images.push_back(image);
        ++reconstruction->components.at(image.component).num_images;
      }
      RegisteredImage& image = reconstruction->images[i];
      const PixelConvention convention = image.camera.convention;
      image.camera = refined.cameras[refined.camera_of_image[i]].WithConvention(convention);
      image.cam_from_world = refined.poses[i];
    }
    std::sort(reconstruction->images.begin(), reconstruction->images.end(),
              [](const RegisteredImage& a, const RegisteredImage& b) { return a.image_id < b.image_id; });
    reconstruction->sparse_points = refiner->Points(&summary.mean_error_px, &summary.observations);
    summary.dense_points_moved = CarryDensePoints(reconstruction, merged_views);
    summary.applied = true;
  }
  summary.points = reconstruction->sparse_points.size();
  summary.seconds = SecondsSince(start);
  return summary;
}

}  // namespace g3ar
