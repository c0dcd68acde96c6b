#include "g3ar/backbone/classical/incremental_mapper.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>

#include <Eigen/SVD>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/stopwatch.h"
#include "g3ar/estimators/absolute_pose.h"
#include "g3ar/estimators/triangulation.h"

namespace g3ar {
namespace {

constexpr double kDegrees = 180.0 / M_PI;

double Median(std::vector<double> values) {
  if (values.empty()) return 0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  return values[mid];
}

struct TrackState {
  std::vector<TrackElement> elements;
  std::vector<uint8_t> inlier;
  bool triangulated = false;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
};

class Mapper {
 public:
  // `no_init`: images an initial pair must not use (those of an earlier, smaller model).
  Mapper(const std::vector<MapperImage>& images, const std::vector<MapperCamera>& cameras,
         const std::vector<PairMatches>& pairs, const MapperOptions& options, std::vector<bool> no_init)
      : images_(images), pairs_(pairs), options_(options), no_init_(std::move(no_init)) {
    for (const MapperCamera& camera : cameras) {
      camera.camera.Check();
      cameras_.push_back(camera.camera);
      focal_known_.push_back(camera.focal_known);
    }
    for (size_t i = 0; i < images.size(); ++i) {
      G3AR_CHECK_ARG(images[i].camera < cameras_.size(), "image {} uses camera {} of {}", i, images[i].camera,
                     cameras_.size());
      for (const Eigen::Vector2d& p : images[i].keypoints) {
        G3AR_CHECK_ARG(p.allFinite(), "image {} has a non-finite keypoint", i);
      }
    }
    for (const PairMatches& pair : pairs) {
      G3AR_CHECK_ARG(pair.image_id1 < images.size() && pair.image_id2 < images.size(),
                     "pair ({}, {}) outside the {} images", pair.image_id1, pair.image_id2, images.size());
      for (const auto& [k1, k2] : pair.matches) {
        G3AR_CHECK_ARG(k1 < images[pair.image_id1].keypoints.size() && k2 < images[pair.image_id2].keypoints.size(),
                       "match ({}, {}) of pair ({}, {}) outside the keypoints", k1, k2, pair.image_id1,
                       pair.image_id2);
      }
    }
    const size_t n = images.size();
    registered_.assign(n, false);
    poses_.assign(n, Rigid3d());
    centers_.assign(n, Eigen::Vector3d::Zero());
    failed_at_.assign(n, 0);
    two_view_tried_.assign(n, false);
    track_of_.resize(n);
    normalized_.resize(n);
    for (size_t i = 0; i < n; ++i) {
      track_of_[i].assign(images[i].keypoints.size(), -1);
      Normalize(i);
    }
    TrackStats track_stats;
    std::vector<std::vector<TrackElement>> built = BuildTracks(pairs, 2, &track_stats);
    size_t longest = 0;
    for (const auto& elements : built) longest = std::max(longest, elements.size());
    LogDebug("classical: {} tracks from {} observations ({} inconsistent, {} observations dropped), longest {}",
             track_stats.tracks, track_stats.observations, track_stats.inconsistent_tracks,
             track_stats.dropped_observations, longest);
    for (auto& elements : built) {
      TrackState track;
      track.inlier.assign(elements.size(), 0);
      track.elements = std::move(elements);
      for (const TrackElement& e : track.elements) track_of_[e.image_id][e.keypoint] = static_cast<int32_t>(tracks_.size());
      tracks_.push_back(std::move(track));
    }
  }

  MapperResult Run() {
    const auto start = std::chrono::steady_clock::now();
    Initialize();
    result_.seconds_initialization = SecondsSince(start);
    size_t last_global = num_registered_;
    while (true) {
      const auto register_start = std::chrono::steady_clock::now();
      const bool added = RegisterNext() || RegisterFromPair();
      result_.seconds_registration += SecondsSince(register_start);
      if (!added) break;
      if (num_registered_ >= options_.global_ba_growth * last_global) {
        GlobalAdjust(options_.global_ba_iterations, options_.global_ba_tolerance, options_.intermediate_ba_max_points);
        DropWeakImages();
        RetriangulateAll();
        last_global = num_registered_;
      }
    }
    GlobalAdjust(options_.final_ba_iterations, options_.final_ba_tolerance, options_.ba_max_points);
    RetriangulateAll();
    if (DropWeakImages() > 0) {  // the points those images held up are adjusted again without them
      GlobalAdjust(options_.global_ba_iterations, options_.global_ba_tolerance, options_.intermediate_ba_max_points);
      DropWeakImages();
    }
    return Finish();
  }

 private:
  // --- geometry helpers ---------------------------------------------------------------------
  void Normalize(size_t image) {
    const Camera& camera = cameras_[images_[image].camera];
    auto& out = normalized_[image];
    out.resize(images_[image].keypoints.size());
    for (size_t k = 0; k < out.size(); ++k) out[k] = camera.CamFromImg(images_[image].keypoints[k]);
  }

  double Focal(size_t image) const { return cameras_[images_[image].camera].fx; }

  double Error(size_t image, uint32_t keypoint, const Eigen::Vector3d& point) const {
    const Eigen::Vector3d p = poses_[image] * point;
    if (!(p.z() > 1e-9)) return std::numeric_limits<double>::infinity();
    return (cameras_[images_[image].camera].ImgFromCam(p) - images_[image].keypoints[keypoint]).norm();
  }

  const Eigen::Vector3d& Center(size_t image) const { return centers_[image]; }
  void UpdateCenter(size_t image) { centers_[image] = poses_[image].Inverse().translation; }
  void UpdateCenters() {
    for (size_t i = 0; i < images_.size(); ++i) UpdateCenter(i);
  }

  // Largest angle between two rays from the cameras to the point (the first 12 against all).
  double MaxAngle(const Eigen::Vector3d& point, const std::vector<size_t>& image_list) const {
    thread_local std::vector<Eigen::Vector3d> rays;
    rays.clear();
    for (size_t image : image_list) rays.push_back((point - Center(image)).normalized());
    double min_cos = 1.0;
    const size_t m = std::min<size_t>(rays.size(), 12);
    for (size_t a = 0; a < m; ++a) {
      for (size_t b = a + 1; b < rays.size(); ++b) min_cos = std::min(min_cos, rays[a].dot(rays[b]));
    }
    return std::acos(std::clamp(min_cos, -1.0, 1.0)) * kDegrees;
  }

  // (Re)triangulates a track from its observations in registered images; false when it does
  // not give a point within the error and angle limits (the track is then left as it was). With
  // three or more views the point comes from the pair of views that most others agree with (a
  // wrong match in a track must not pull the point towards itself), then from all that agree.
  bool Triangulate(size_t t) {
    TrackState& track = tracks_[t];
    std::vector<size_t> use;
    for (size_t e = 0; e < track.elements.size(); ++e) {
      if (registered_[track.elements[e].image_id]) use.push_back(e);
    }
    if (use.size() < 2) return false;
    const auto solve = [&](const std::vector<size_t>& subset) {
      std::vector<Matrix3x4d> poses;
      std::vector<Eigen::Vector2d> rays;
      for (size_t e : subset) {
        const TrackElement& element = track.elements[e];
        poses.push_back(poses_[element.image_id].ToMatrix3x4());
        rays.push_back(normalized_[element.image_id][element.keypoint]);
      }
      return TriangulateDlt(poses, rays);
    };
    const auto agreeing = [&](const Eigen::Vector3d& X) {
      std::vector<size_t> good;
      for (size_t e : use) {
        const TrackElement& element = track.elements[e];
        if (Error(element.image_id, element.keypoint, X) <= options_.max_reprojection_error_px) good.push_back(e);
      }
      return good;
    };
    std::vector<size_t> best;
    if (use.size() == 2) {
      const Eigen::Vector3d X = solve(use);
      if (X.allFinite()) best = agreeing(X);
    } else {
      // All pairs of up to 10 views, else 45 pairs spread over the track.
      std::vector<std::pair<size_t, size_t>> candidates;
      const size_t m = use.size();
      if (m <= 10) {
        for (size_t a = 0; a < m; ++a) {
          for (size_t b = a + 1; b < m; ++b) candidates.emplace_back(a, b);
        }
      } else {
        for (size_t k = 0; k < 45; ++k) {
          const size_t a = (k * 7) % m, b = (a + 1 + (k * 13) % (m - 1)) % m;
          candidates.emplace_back(std::min(a, b), std::max(a, b));
        }
      }
      for (const auto& [a, b] : candidates) {
        if (a == b) continue;
        const Eigen::Vector3d X = solve({use[a], use[b]});
        if (!X.allFinite()) continue;
        std::vector<size_t> good = agreeing(X);
        if (good.size() > best.size()) best = std::move(good);
        if (best.size() == m) break;
      }
    }
    if (best.size() < 2) return false;
    Eigen::Vector3d X = solve(best);
    if (!X.allFinite()) return false;
    std::vector<size_t> good = agreeing(X);
    if (good.size() < 2) return false;
    std::vector<size_t> image_list;
    for (size_t e : good) image_list.push_back(track.elements[e].image_id);
    if (MaxAngle(X, image_list) < options_.min_triangulation_angle_deg) return false;
    std::fill(track.inlier.begin(), track.inlier.end(), 0);
    for (size_t e : good) track.inlier[e] = 1;
    track.position = X;
    track.triangulated = true;
    return true;
  }

  // Keeps the observations of a triangulated track that are within the error limit (completing
  // it with registered images not yet counted); untriangulates it when too little remains.
  void Filter(size_t t) {
    TrackState& track = tracks_[t];
    if (!track.triangulated) return;
    std::vector<size_t> image_list;
    for (size_t e = 0; e < track.elements.size(); ++e) {
      const TrackElement& element = track.elements[e];
      const bool ok = registered_[element.image_id] &&
                      Error(element.image_id, element.keypoint, track.position) <= options_.max_reprojection_error_px;
      track.inlier[e] = ok ? 1 : 0;
      if (ok) image_list.push_back(element.image_id);
    }
    if (image_list.size() < 2 || MaxAngle(track.position, image_list) < options_.min_triangulation_angle_deg) {
      track.triangulated = false;
      std::fill(track.inlier.begin(), track.inlier.end(), 0);
    }
  }

  // A point that some registered views of its track disagree with (it was triangulated from a
  // few views, later ones see it elsewhere) is triangulated again from the consensus of all its
  // views, and kept when more of them agree.
  void Reconsider(size_t t) {
    TrackState& track = tracks_[t];
    if (!track.triangulated) return;
    size_t registered = 0, inliers = 0;
    for (size_t e = 0; e < track.elements.size(); ++e) {
      registered += registered_[track.elements[e].image_id] ? 1 : 0;
      inliers += track.inlier[e];
    }
    if (inliers == registered) return;
    const TrackState before = track;
    if (!Triangulate(t)) {
      track = before;
      return;
    }
    size_t after = 0;
    for (uint8_t inlier : track.inlier) after += inlier;
    if (after <= inliers) track = before;
  }

  void RetriangulateAll() {
    for (size_t t = 0; t < tracks_.size(); ++t) {
      if (!tracks_[t].triangulated) Triangulate(t);
    }
  }

  // --- initial pair ---------------------------------------------------------------------------
  std::vector<cv::Point2d> Rays(size_t image, const std::vector<uint32_t>& keypoints) const {
    std::vector<cv::Point2d> out;
    out.reserve(keypoints.size());
    for (uint32_t k : keypoints) out.emplace_back(normalized_[image][k].x(), normalized_[image][k].y());
    return out;
  }

  // Essential-matrix inliers (with cheirality) and the relative pose of a pair.
  int RelativePose(size_t i, size_t j, const std::vector<uint32_t>& k1, const std::vector<uint32_t>& k2,
                   Rigid3d* second_from_first, std::vector<uint8_t>* inliers) const {
    const std::vector<cv::Point2d> p1 = Rays(i, k1), p2 = Rays(j, k2);
    const double threshold = options_.ransac_error_px / (0.5 * (Focal(i) + Focal(j)));
    cv::Mat mask;
    cv::Mat E = cv::findEssentialMat(p1, p2, 1.0, cv::Point2d(0, 0), cv::RANSAC, 0.9999, threshold, mask);
    if (E.rows < 3 || E.cols != 3) return 0;
    E = E.rowRange(0, 3).clone();
    cv::Mat R, t;
    const int count = cv::recoverPose(E, p1, p2, R, t, 1.0, cv::Point2d(0, 0), mask);
    Eigen::Matrix3d rotation;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) rotation(r, c) = R.at<double>(r, c);
    }
    *second_from_first = Rigid3d(Eigen::Quaterniond(rotation),
                                 Eigen::Vector3d(t.at<double>(0), t.at<double>(1), t.at<double>(2)));
    inliers->assign(k1.size(), 0);
    for (size_t m = 0; m < k1.size(); ++m) (*inliers)[m] = mask.at<uint8_t>(static_cast<int>(m)) ? 1 : 0;
    return count;
  }

  // For a camera without a focal prior shared by both images: the focal length from F, kept
  // when it explains more of the pair's matches than the default guess.
  void MaybeEstimateFocal(size_t i, size_t j, const std::vector<uint32_t>& k1, const std::vector<uint32_t>& k2) {
    const uint32_t c = images_[i].camera;
    if (!options_.estimate_unknown_focal || c != images_[j].camera || focal_known_[c] || focal_estimated_[c]) return;
    focal_estimated_[c] = true;
    std::vector<cv::Point2d> x1, x2;
    for (size_t m = 0; m < k1.size(); ++m) {
      x1.emplace_back(images_[i].keypoints[k1[m]].x(), images_[i].keypoints[k1[m]].y());
      x2.emplace_back(images_[j].keypoints[k2[m]].x(), images_[j].keypoints[k2[m]].y());
    }
    const cv::Mat F = cv::findFundamentalMat(x1, x2, cv::FM_RANSAC, 1.0, 0.999);
    if (F.rows != 3) return;
    Eigen::Matrix3d f_matrix;
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) f_matrix(r, col) = F.at<double>(r, col);
    }
    Camera& camera = cameras_[c];
    const double longer = std::max(camera.width, camera.height);
    const double focal = FocalFromFundamental(f_matrix, {camera.cx, camera.cy}, 0.3 * longer, 3.0 * longer);
    Rigid3d pose;
    std::vector<uint8_t> mask;
    const int before = RelativePose(i, j, k1, k2, &pose, &mask);
    const Camera previous = camera;
    const double aspect = camera.fy / camera.fx;
    camera.fx = focal;
    camera.fy = aspect * focal;
    RenormalizeCamera(c);
    const int after = RelativePose(i, j, k1, k2, &pose, &mask);
    if (after < 1.05 * before) {
      camera = previous;
      RenormalizeCamera(c);
    } else {
      LogDebug("classical: focal of camera {} estimated from F: {:.1f} px (was {:.1f})", c, focal,
               previous.fx);
    }
  }

  void RenormalizeCamera(uint32_t camera) {
    for (size_t i = 0; i < images_.size(); ++i) {
      if (images_[i].camera == camera) Normalize(i);
    }
  }

  void Initialize() {
    focal_estimated_.assign(cameras_.size(), false);
    std::vector<size_t> order(pairs_.size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](size_t a, size_t b) { return pairs_[a].matches.size() > pairs_[b].matches.size(); });
    int tried = 0;
    size_t best_inliers = 0;
    double best_angle = 0;
    for (size_t index : order) {
      const PairMatches& pair = pairs_[index];
      if (pair.matches.size() < static_cast<size_t>(options_.min_init_inliers)) break;
      if (tried++ >= options_.max_init_pairs) break;
      const size_t i = pair.image_id1, j = pair.image_id2;
      if (no_init_[i] || no_init_[j]) {
        --tried;
        continue;
      }
      std::vector<uint32_t> k1, k2;
      for (const auto& [a, b] : pair.matches) {
        k1.push_back(a);
        k2.push_back(b);
      }
      MaybeEstimateFocal(i, j, k1, k2);
      Rigid3d pose;
      std::vector<uint8_t> mask;
      const int inliers = RelativePose(i, j, k1, k2, &pose, &mask);
      best_inliers = std::max<size_t>(best_inliers, inliers);
      if (inliers < options_.min_init_inliers) continue;
      // Parallax of the inliers.
      std::vector<double> angles;
      const Matrix3x4d P1 = Rigid3d().ToMatrix3x4(), P2 = pose.ToMatrix3x4();
      const Eigen::Vector3d c1 = Eigen::Vector3d::Zero(), c2 = pose.Inverse().translation;
      for (size_t m = 0; m < k1.size(); ++m) {
        if (!mask[m]) continue;
        const Eigen::Vector3d X = TriangulateDlt({P1, P2}, {normalized_[i][k1[m]], normalized_[j][k2[m]]});
        if (X.allFinite()) angles.push_back(RayAngle(X, c1, c2) * kDegrees);
      }
      const double angle = Median(angles);
      best_angle = std::max(best_angle, angle);
      if (angle < options_.min_init_angle_deg) continue;

      registered_[i] = registered_[j] = true;
      num_registered_ = 2;
      poses_[i] = Rigid3d();
      poses_[j] = pose;
      UpdateCenter(i);
      UpdateCenter(j);
      result_.init_image1 = static_cast<int>(i);
      result_.init_image2 = static_cast<int>(j);
      for (size_t t = 0; t < tracks_.size(); ++t) Triangulate(t);
      GlobalAdjust(options_.global_ba_iterations, options_.global_ba_tolerance, options_.intermediate_ba_max_points);
      RetriangulateAll();
      size_t points = 0;
      for (const TrackState& track : tracks_) points += track.triangulated ? 1 : 0;
      if (points >= static_cast<size_t>(options_.min_init_inliers) / 2) return;
      // The adjustment did not hold up: try the next pair.
      registered_[i] = registered_[j] = false;
      num_registered_ = 0;
      for (TrackState& track : tracks_) {
        track.triangulated = false;
        std::fill(track.inlier.begin(), track.inlier.end(), 0);
      }
    }
    if (pairs_.empty() || order.empty() || pairs_[order[0]].matches.size() < static_cast<size_t>(options_.min_init_inliers)) {
      G3AR_THROW_RUNTIME("no initial pair: the best pair has {} matches, {} needed",
                         pairs_.empty() ? 0 : pairs_[order[0]].matches.size(), options_.min_init_inliers);
    }
    G3AR_THROW_RUNTIME(
        "no initial pair: best essential-matrix inliers {} (need {}), best median triangulation angle {:.2f} deg "
        "(need {}) over {} pairs tried",
        best_inliers, options_.min_init_inliers, best_angle, options_.min_init_angle_deg, tried);
  }

  // --- registration ---------------------------------------------------------------------------
  size_t Correspondences(size_t image) const {
    size_t count = 0;
    for (int32_t t : track_of_[image]) count += t >= 0 && tracks_[t].triangulated ? 1 : 0;
    return count;
  }

  bool RegisterNext() {
    std::vector<std::pair<size_t, size_t>> candidates;  // (count, image)
    for (size_t i = 0; i < images_.size(); ++i) {
      if (registered_[i]) continue;
      const size_t count = Correspondences(i);
      // An image that failed is tried again only once it sees clearly more points.
      if (count >= static_cast<size_t>(options_.min_pnp_inliers) && count > 1.2 * failed_at_[i]) {
        candidates.emplace_back(count, i);
      }
    }
    std::sort(candidates.begin(), candidates.end(), std::greater<>());
    for (const auto& [count, image] : candidates) {
      if (Register(image)) return true;
      failed_at_[image] = count;
    }
    return false;
  }

  bool Register(size_t image) {
    std::vector<Eigen::Vector3d> object;
    std::vector<Eigen::Vector2d> rays;
    std::vector<uint32_t> keypoints;
    for (uint32_t k = 0; k < track_of_[image].size(); ++k) {
      const int32_t t = track_of_[image][k];
      if (t < 0 || !tracks_[t].triangulated) continue;
      object.push_back(tracks_[t].position);
      rays.push_back(normalized_[image][k]);
      keypoints.push_back(k);
    }
    if (object.size() < static_cast<size_t>(options_.min_pnp_inliers)) return false;
    const double threshold = options_.ransac_error_px / Focal(image);
    AbsolutePoseOptions pnp;
    pnp.max_error = threshold;
    pnp.min_inliers = static_cast<size_t>(options_.min_pnp_inliers);
    const std::optional<Rigid3d> solved = EstimateAbsolutePose(object, rays, pnp);
    if (!solved) return false;
    const Rigid3d& pose = *solved;
    size_t count = 0;
    for (size_t m = 0; m < object.size(); ++m) {
      const Eigen::Vector3d p = pose * object[m];
      if (p.z() > 0 && (p.head<2>() / p.z() - rays[m]).norm() <= threshold) ++count;
    }
    if (count < static_cast<size_t>(options_.min_pnp_inliers) || count < options_.min_pnp_inlier_ratio * object.size()) {
      return false;
    }
    if (!Accept(image, pose)) return false;
    LogDebug("classical: image {} registered from {} of {} correspondences", image, count, object.size());
    return true;
  }

  // Registers `image` at `pose` and triangulates or re-checks its tracks; false for a non-finite pose.
  bool Accept(size_t image, const Rigid3d& pose) {
    if (!pose.translation.allFinite() || !pose.rotation.coeffs().allFinite()) return false;
    poses_[image] = pose;
    UpdateCenter(image);
    registered_[image] = true;
    ++num_registered_;
    for (int32_t t : track_of_[image]) {
      if (t < 0) continue;
      if (tracks_[t].triangulated) {
        Filter(t);
        Reconsider(t);
      } else {
        Triangulate(t);
      }
    }
    if (options_.local_ba_images > 0) LocalAdjust(image);
    return true;
  }

  // Two-view registration, for an image PnP cannot place: its keypoints matched to a registered
  // image mostly see parts of the scene no other image sees (a strip end, a turn), so few of
  // them lie on triangulated points. The relative pose comes from the essential matrix of the
  // pair with the most matches to a registered image (>= min_two_view_inliers inliers), scaled by
  // the points the image does see, or from PnP on those few points; a pose must put
  // >= min_two_view_inliers of the pair's matches on its epipolar lines, and >= min_two_view_points
  // of the points (and at least half) within ransac_error_px. Tries each image once; true when one
  // was registered.
  bool RegisterFromPair() {
    if (options_.min_two_view_inliers <= 0) return false;
    std::vector<std::tuple<size_t, size_t, size_t>> candidates;  // (matches, pair, image)
    for (size_t p = 0; p < pairs_.size(); ++p) {
      const PairMatches& pair = pairs_[p];
      const size_t a = pair.image_id1, b = pair.image_id2;
      if (registered_[a] == registered_[b] || pair.matches.size() < static_cast<size_t>(options_.min_two_view_inliers)) {
        continue;
      }
      const size_t image = registered_[a] ? b : a;
      if (!two_view_tried_[image]) candidates.emplace_back(pair.matches.size(), p, image);
    }
    std::sort(candidates.begin(), candidates.end(), std::greater<>());
    for (const auto& [count, p, image] : candidates) {
      if (two_view_tried_[image]) continue;  // its best pair came first
      two_view_tried_[image] = true;
      if (RegisterFromPair(image, pairs_[p])) return true;
    }
    return false;
  }

  // Matches of `pair` (other, image keypoints) within `threshold` (normalized units, Sampson)
  // of the epipolar geometry of image_from_other.
  size_t EpipolarInliers(size_t other, size_t image, const std::vector<uint32_t>& k_other,
                         const std::vector<uint32_t>& k_image, const Rigid3d& image_from_other, double threshold) const {
    const Eigen::Vector3d& t = image_from_other.translation;
    Eigen::Matrix3d skew;
    skew << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
    const Eigen::Matrix3d E = skew * image_from_other.rotation.toRotationMatrix();
    size_t count = 0;
    for (size_t m = 0; m < k_other.size(); ++m) {
      const Eigen::Vector3d x1 = normalized_[other][k_other[m]].homogeneous(), x2 = normalized_[image][k_image[m]].homogeneous();
      const Eigen::Vector3d Ex1 = E * x1, Etx2 = E.transpose() * x2;
      const double numerator = x2.dot(Ex1);
      const double denominator = Ex1.head<2>().squaredNorm() + Etx2.head<2>().squaredNorm();
      if (denominator > 0 && numerator * numerator / denominator <= threshold * threshold) ++count;
    }
    return count;
  }

  bool RegisterFromPair(size_t image, const PairMatches& pair) {
    const bool first = pair.image_id1 == image;
    const size_t other = first ? pair.image_id2 : pair.image_id1;
    std::vector<uint32_t> k_other, k_image;
    for (const auto& [k1, k2] : pair.matches) {
      k_other.push_back(first ? k2 : k1);
      k_image.push_back(first ? k1 : k2);
    }
    const double threshold = options_.ransac_error_px / Focal(image);
    // The image's keypoints on triangulated points.
    std::vector<Eigen::Vector3d> world;
    std::vector<Eigen::Vector2d> rays;
    for (uint32_t k = 0; k < track_of_[image].size(); ++k) {
      const int32_t track = track_of_[image][k];
      if (track < 0 || !tracks_[track].triangulated) continue;
      world.push_back(tracks_[track].position);
      rays.push_back(normalized_[image][k]);
    }
    if (world.size() < static_cast<size_t>(options_.min_two_view_points)) {
      LogDebug("classical: image {}: {} points for two-view registration from image {}, {} needed", image,
               world.size(), other, options_.min_two_view_points);
      return false;
    }
    const auto points_agreeing = [&](const Rigid3d& pose) {
      size_t agree = 0;
      for (size_t m = 0; m < world.size(); ++m) {
        const Eigen::Vector3d p = pose * world[m];
        if (p.z() > 0 && (p.head<2>() / p.z() - rays[m]).norm() <= threshold) ++agree;
      }
      return agree;
    };
    std::vector<std::pair<Rigid3d, const char*>> candidates;
    // (a) The pair's essential matrix, scaled by the points (each point's least-squares scale
    // along the baseline; the median). On flat ground E may pick the wrong one of the two
    // decompositions, hence (b).
    Rigid3d image_from_other;
    std::vector<uint8_t> mask;
    if (RelativePose(other, image, k_other, k_image, &image_from_other, &mask) >= options_.min_two_view_inliers) {
      const Eigen::Matrix3d R = image_from_other.rotation.toRotationMatrix();
      const Eigen::Vector3d t = image_from_other.translation.normalized();
      std::vector<double> scales;
      for (size_t m = 0; m < world.size(); ++m) {
        const Eigen::Vector3d a = R * (poses_[other] * world[m]);
        const Eigen::Vector2d& n = rays[m];
        // (a + s t) projects to n: s (n t_z - t_xy) = a_xy - n a_z, least squares in s.
        const Eigen::Vector2d d(n.x() * t.z() - t.x(), n.y() * t.z() - t.y());
        const Eigen::Vector2d c(a.x() - n.x() * a.z(), a.y() - n.y() * a.z());
        const double s = d.squaredNorm() > 1e-12 ? c.dot(d) / d.squaredNorm() : 0.0;
        if (s > 0 && std::isfinite(s)) scales.push_back(s);
      }
      if (!scales.empty()) {
        candidates.emplace_back(Rigid3d(image_from_other.rotation, Median(scales) * t) * poses_[other], "essential");
      }
    }
    // (b) PnP on those few points, then held to the pair's epipolar geometry below.
    if (world.size() >= 4) {
      AbsolutePoseOptions pnp;
      pnp.max_error = threshold;
      pnp.max_iterations = 500;
      pnp.confidence = 0.999;
      pnp.min_inliers = static_cast<size_t>(options_.min_two_view_points);
      pnp.refine = false;
      if (const auto pose = EstimateAbsolutePose(world, rays, pnp)) {
        candidates.emplace_back(*pose, "few-point PnP");
      }
    }
    // A candidate must explain the pair (>= min_two_view_inliers matches on its epipolar lines)
    // and the points (>= min_two_view_points of them, and at least half).
    for (const auto& [pose, source] : candidates) {
      if (!pose.translation.allFinite() || !pose.rotation.coeffs().allFinite()) continue;
      const size_t epipolar = EpipolarInliers(other, image, k_other, k_image, pose * poses_[other].Inverse(), threshold);
      const size_t agree = points_agreeing(pose);
      LogDebug("classical: image {}: two-view pose from image {} ({}): {} of {} matches on epipolar lines, {} of {} "
               "points", image, other, source, epipolar, k_other.size(), agree, world.size());
      if (epipolar < static_cast<size_t>(options_.min_two_view_inliers) || 2 * epipolar < k_other.size() ||
          agree < static_cast<size_t>(options_.min_two_view_points) || 2 * agree < world.size()) {
        continue;
      }
      if (!Accept(image, pose)) continue;
      LogDebug("classical: image {} registered from its pair with image {} ({})", image, other, source);
      return true;
    }
    return false;
  }

  // --- bundle adjustment ----------------------------------------------------------------------
  std::vector<uint32_t> CameraOfImage() const {
    std::vector<uint32_t> out(images_.size());
    for (size_t i = 0; i < images_.size(); ++i) out[i] = images_[i].camera;
    return out;
  }

  void Adjust(const std::vector<size_t>& point_tracks, const BundleAdjustmentGauge& gauge, int iterations,
              double tolerance) {
    std::vector<BundleObservation> observations;
    std::vector<Eigen::Vector3d> positions;
    positions.reserve(point_tracks.size());
    for (size_t t : point_tracks) {
      const TrackState& track = tracks_[t];
      const uint32_t point = static_cast<uint32_t>(positions.size());
      positions.push_back(track.position);
      for (size_t e = 0; e < track.elements.size(); ++e) {
        if (!track.inlier[e]) continue;
        const TrackElement& element = track.elements[e];
        observations.push_back({element.image_id, point, images_[element.image_id].keypoints[element.keypoint]});
      }
    }
    BundleAdjustmentOptions options = options_.bundle_adjustment;
    options.max_iterations = iterations;
    options.function_tolerance = tolerance;
    const auto start = std::chrono::steady_clock::now();
    const BundleAdjustmentSummary summary =
        BundleAdjust(observations, CameraOfImage(), &cameras_, &poses_, &positions, options, gauge);
    result_.seconds_bundle_adjustment += SecondsSince(start);
    LogDebug("classical: adjustment of {} poses ({} variable), {} points, {} residuals: {} iterations, {:.3f} s, rmse "
             "{:.3f} -> {:.3f} px",
             num_registered_, gauge.variable_poses.empty() ? num_registered_ : gauge.variable_poses.size(),
             positions.size(), summary.residuals, summary.iterations, summary.seconds, summary.initial_rmse_px,
             summary.final_rmse_px);
    if (!summary.usable) G3AR_THROW_RUNTIME("bundle adjustment failed numerically ({} residuals)", summary.residuals);
    for (size_t p = 0; p < point_tracks.size(); ++p) tracks_[point_tracks[p]].position = positions[p];
    UpdateCenters();
  }

  void GlobalAdjust(int iterations, double tolerance, size_t max_points) {
    std::vector<size_t> point_tracks, rest;
    for (size_t t = 0; t < tracks_.size(); ++t) {
      if (tracks_[t].triangulated) point_tracks.push_back(t);
    }
    if (max_points > 0 && point_tracks.size() > max_points) {
      std::vector<size_t> length(tracks_.size(), 0);
      for (size_t t : point_tracks) {
        for (uint8_t inlier : tracks_[t].inlier) length[t] += inlier;
      }
      std::stable_sort(point_tracks.begin(), point_tracks.end(),
                       [&](size_t a, size_t b) { return length[a] > length[b]; });
      rest.assign(point_tracks.begin() + max_points, point_tracks.end());
      point_tracks.resize(max_points);
    }
    BundleAdjustmentGauge gauge;
    gauge.constant_poses = {static_cast<uint32_t>(result_.init_image1)};
    gauge.scale_image = result_.init_image2;
    Adjust(point_tracks, gauge, iterations, tolerance);
    ++result_.global_adjustments;
    for (size_t i = 0; i < images_.size(); ++i) Normalize(i);
    for (size_t t : point_tracks) {
      Filter(t);
      Reconsider(t);
    }
    for (size_t t : rest) {
      if (!Triangulate(t)) {
        tracks_[t].triangulated = false;
        std::fill(tracks_[t].inlier.begin(), tracks_[t].inlier.end(), 0);
      }
    }
  }

  void LocalAdjust(size_t image) {
    // The registered images sharing the most triangulated tracks with `image`.
    std::vector<size_t> shared(images_.size(), 0);
    for (int32_t t : track_of_[image]) {
      if (t < 0 || !tracks_[t].triangulated) continue;
      const TrackState& track = tracks_[t];
      for (size_t e = 0; e < track.elements.size(); ++e) {
        if (track.inlier[e] && track.elements[e].image_id != image) ++shared[track.elements[e].image_id];
      }
    }
    std::vector<size_t> order;
    for (size_t i = 0; i < images_.size(); ++i) {
      if (shared[i] > 0) order.push_back(i);
    }
    std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return shared[a] > shared[b]; });
    std::vector<uint32_t> variable = {static_cast<uint32_t>(image)};
    for (size_t k = 0; k < order.size() && variable.size() < static_cast<size_t>(options_.local_ba_images); ++k) {
      variable.push_back(static_cast<uint32_t>(order[k]));
    }
    // The points the new image sees (each once): they tie it to its neighbours.
    std::vector<size_t> point_tracks;
    for (uint32_t k = 0; k < track_of_[image].size(); ++k) {
      const int32_t t = track_of_[image][k];
      if (t >= 0 && tracks_[t].triangulated) point_tracks.push_back(static_cast<size_t>(t));
    }
    std::sort(point_tracks.begin(), point_tracks.end());
    point_tracks.erase(std::unique(point_tracks.begin(), point_tracks.end()), point_tracks.end());
    BundleAdjustmentGauge gauge;
    gauge.variable_poses = variable;
    gauge.constant_intrinsics = true;
    // With every registered image variable, fix the gauge as a global adjustment does.
    gauge.constant_poses = {static_cast<uint32_t>(result_.init_image1)};
    if (variable.size() >= num_registered_) gauge.scale_image = result_.init_image2;
    Adjust(point_tracks, gauge, options_.local_ba_iterations, options_.global_ba_tolerance);
    ++result_.local_adjustments;
    for (size_t t : point_tracks) Filter(t);
  }

  // Images left with too few observations, or keeping too small a share of the points they see
  // (a pose that fits a look-alike part of the model: healthy images keep > 95% of theirs), lose
  // their registration; returns how many did.
  size_t DropWeakImages() {
    size_t total = 0;
    bool dropped = true;
    while (dropped) {
      dropped = false;
      std::vector<size_t> count(images_.size(), 0);
      for (const TrackState& track : tracks_) {
        if (!track.triangulated) continue;
        for (size_t e = 0; e < track.elements.size(); ++e) count[track.elements[e].image_id] += track.inlier[e];
      }
      for (size_t i = 0; i < images_.size(); ++i) {
        if (!registered_[i] || static_cast<int>(i) == result_.init_image1 || static_cast<int>(i) == result_.init_image2) {
          continue;
        }
        const size_t seen = Correspondences(i);
        if (count[i] < static_cast<size_t>(options_.min_image_observations) ||
            count[i] < options_.min_image_inlier_ratio * seen) {
          LogDebug("classical: image {} unregistered: keeps {} of the {} points it sees", i, count[i], seen);
          registered_[i] = false;
          failed_at_[i] = seen;
          --num_registered_;
          dropped = true;
          ++total;
        }
      }
      if (dropped) {
        for (size_t t = 0; t < tracks_.size(); ++t) Filter(t);
      }
    }
    return total;
  }

  MapperResult Finish() {
    // Why images stayed out (their pairs, R: registered partner), for diagnosis.
    for (size_t i = 0; i < images_.size() && LogEnabled(LogLevel::kDebug); ++i) {
      if (!registered_[i]) {
        size_t tracks = 0;
        for (int32_t t : track_of_[i]) tracks += t >= 0 ? 1 : 0;
        std::string partners;
        for (const PairMatches& pair : pairs_) {
          if (pair.image_id1 != i && pair.image_id2 != i) continue;
          const size_t other = pair.image_id1 == i ? pair.image_id2 : pair.image_id1;
          partners += fmt::format(" {}{}:{}", other, registered_[other] ? "R" : "", pair.matches.size());
        }
        LogDebug("classical: image {} not registered: {} keypoints in tracks, {} see points, last failed with {}; pairs{}", i,
                 tracks, Correspondences(i), failed_at_[i], partners);
      }
    }
    result_.cameras = cameras_;
    result_.registered = registered_;
    result_.cam_from_world = poses_;
    result_.num_tracks = tracks_.size();
    double error_sum = 0;
    size_t error_count = 0;
    for (const TrackState& track : tracks_) {
      if (!track.triangulated) continue;
      MapperPoint point;
      point.position = track.position;
      std::vector<size_t> image_list;
      for (size_t e = 0; e < track.elements.size(); ++e) {
        if (!track.inlier[e]) continue;
        const TrackElement& element = track.elements[e];
        point.observations.push_back(element);
        point.errors_px.push_back(Error(element.image_id, element.keypoint, track.position));
        image_list.push_back(element.image_id);
        error_sum += point.errors_px.back();
        ++error_count;
      }
      point.max_angle_deg = MaxAngle(track.position, image_list);
      result_.points.push_back(std::move(point));
    }
    for (size_t i = 0; i < images_.size(); ++i) {
      if (!registered_[i]) result_.cam_from_world[i] = Rigid3d();
    }
    result_.mean_reprojection_error_px = error_count > 0 ? error_sum / error_count : 0;
    return std::move(result_);
  }

  const std::vector<MapperImage>& images_;
  const std::vector<PairMatches>& pairs_;
  const MapperOptions& options_;
  std::vector<bool> no_init_;
  std::vector<Camera> cameras_;
  std::vector<bool> focal_known_, focal_estimated_;
  std::vector<TrackState> tracks_;
  std::vector<std::vector<int32_t>> track_of_;
  std::vector<std::vector<Eigen::Vector2d>> normalized_;
  std::vector<bool> registered_;
  std::vector<Rigid3d> poses_;
  std::vector<Eigen::Vector3d> centers_;  // camera centres of poses_
  std::vector<size_t> failed_at_;
  std::vector<bool> two_view_tried_;
  size_t num_registered_ = 0;
  MapperResult result_;
};

}  // namespace

void MapperOptions::Check() const {
  G3AR_CHECK_ARG(min_init_inliers >= 8, "min_init_inliers must be >= 8, got {}", min_init_inliers);
  G3AR_CHECK_ARG(min_init_angle_deg >= 0, "min_init_angle_deg must be >= 0, got {}", min_init_angle_deg);
  G3AR_CHECK_ARG(max_init_pairs > 0, "max_init_pairs must be positive, got {}", max_init_pairs);
  G3AR_CHECK_ARG(min_pnp_inliers >= 6, "min_pnp_inliers must be >= 6, got {}", min_pnp_inliers);
  G3AR_CHECK_ARG(min_pnp_inlier_ratio >= 0 && min_pnp_inlier_ratio <= 1, "min_pnp_inlier_ratio must be in [0, 1]");
  G3AR_CHECK_ARG(ransac_error_px > 0 && max_reprojection_error_px > 0, "error thresholds must be positive");
  G3AR_CHECK_ARG(min_triangulation_angle_deg >= 0, "min_triangulation_angle_deg must be >= 0");
  G3AR_CHECK_ARG(min_image_observations >= 0, "min_image_observations must be >= 0");
  G3AR_CHECK_ARG(min_two_view_inliers == 0 || min_two_view_inliers >= 8,
                 "min_two_view_inliers must be 0 (off) or >= 8, got {}", min_two_view_inliers);
  G3AR_CHECK_ARG(min_two_view_points >= 1, "min_two_view_points must be >= 1, got {}", min_two_view_points);
  G3AR_CHECK_ARG(min_image_inlier_ratio >= 0 && min_image_inlier_ratio <= 1, "min_image_inlier_ratio must be in [0, 1]");
  G3AR_CHECK_ARG(local_ba_images >= 0 && local_ba_iterations >= 1, "local adjustment sizes must be >= 0 / positive");
  G3AR_CHECK_ARG(global_ba_growth > 1, "global_ba_growth must be > 1, got {}", global_ba_growth);
  G3AR_CHECK_ARG(global_ba_iterations >= 1 && final_ba_iterations >= 1, "adjustment iterations must be positive");
  G3AR_CHECK_ARG(global_ba_tolerance > 0 && final_ba_tolerance > 0, "adjustment tolerances must be positive");
  G3AR_CHECK_ARG(max_models >= 1, "max_models must be >= 1, got {}", max_models);
  G3AR_CHECK_ARG(min_model_fraction >= 0 && min_model_fraction <= 1, "min_model_fraction must be in [0, 1]");
  bundle_adjustment.Check();
}

size_t MapperResult::NumRegistered() const {
  return static_cast<size_t>(std::count(registered.begin(), registered.end(), true));
}

double FocalFromFundamental(const Eigen::Matrix3d& F, const Eigen::Vector2d& principal_point, double min_focal,
                            double max_focal) {
  G3AR_CHECK_ARG(F.allFinite(), "F must be finite");
  G3AR_CHECK_ARG(min_focal > 0 && max_focal > min_focal, "focal range [{}, {}] is empty", min_focal, max_focal);
  const auto cost = [&](double log_focal) {
    const double f = std::exp(log_focal);
    Eigen::Matrix3d K;
    K << f, 0, principal_point.x(), 0, f, principal_point.y(), 0, 0, 1;
    const Eigen::Matrix3d E = K.transpose() * F * K;
    const Eigen::Vector3d s = Eigen::JacobiSVD<Eigen::Matrix3d>(E).singularValues();
    return (s(0) - s(1)) / (s(0) + s(1) + 1e-300);
  };
  const double lo = std::log(min_focal), hi = std::log(max_focal);
  constexpr int kSteps = 200;
  double best = lo, best_cost = std::numeric_limits<double>::infinity();
  for (int k = 0; k <= kSteps; ++k) {
    const double x = lo + (hi - lo) * k / kSteps;
    const double c = cost(x);
    if (c < best_cost) {
      best_cost = c;
      best = x;
    }
  }
  // Golden-section refinement around the best sample.
  const double step = (hi - lo) / kSteps;
  double a = std::max(lo, best - step), b = std::min(hi, best + step);
  const double golden = 0.5 * (std::sqrt(5.0) - 1.0);
  for (int k = 0; k < 60; ++k) {
    const double x1 = b - golden * (b - a), x2 = a + golden * (b - a);
    if (cost(x1) < cost(x2)) {
      b = x2;
    } else {
      a = x1;
    }
  }
  return std::exp(0.5 * (a + b));
}

MapperResult ReconstructIncrementally(const std::vector<MapperImage>& images, const std::vector<MapperCamera>& cameras,
                                      const std::vector<PairMatches>& pairs, const MapperOptions& options) {
  options.Check();
  G3AR_CHECK_ARG(!cameras.empty() || images.empty(), "images without cameras");
  // A model that stops short (its initial pair sat in a weakly tied part of the chunk, e.g. two
  // passes over the same ground) is grown again from a pair outside it; the largest model wins.
  MapperResult best;
  bool have = false;
  std::vector<bool> no_init(images.size(), false);
  for (int attempt = 0; attempt < options.max_models; ++attempt) {
    MapperResult result;
    try {
      result = Mapper(images, cameras, pairs, options, no_init).Run();
    } catch (const std::runtime_error& error) {
      if (!have) throw;
      LogDebug("classical: no further model: {}", error.what());
      break;
    }
    LogDebug("classical: model {} registers {} of {} images", attempt, result.NumRegistered(), images.size());
    if (!have || result.NumRegistered() > best.NumRegistered()) best = std::move(result);
    have = true;
    if (best.NumRegistered() >= options.min_model_fraction * images.size()) break;
    for (size_t i = 0; i < images.size(); ++i) {
      if (best.registered[i]) no_init[i] = true;
    }
    if (result.registered.size() == images.size()) {
      for (size_t i = 0; i < images.size(); ++i) {
        if (result.registered[i]) no_init[i] = true;
      }
    }
  }
  return best;
}

}  // namespace g3ar
