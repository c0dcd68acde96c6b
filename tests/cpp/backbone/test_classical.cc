// The classical backbone: tracks, bundle adjustment, incremental mapping on constructed
// geometry, focal length from F, and the backbone itself on the rendered tiny survey.
#include <algorithm>
#include <map>
#include <random>
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/backbone/chunk_scheduler.h"
#include "g3ar/backbone/classical_backbone.h"
#include "g3ar/eval/metrics.h"
#include "g3ar/features/sift_matcher.h"
#include "g3ar/synth/survey.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

namespace {

// A nadir survey over rough terrain: `rows` x `cols` cameras at height 50 looking down, with
// random tilts up to ~6 degrees; points on a 120 x 90 m patch with up to 12 m of relief.
struct TestScene {
  Camera camera;
  std::vector<Rigid3d> cam_from_world;
  std::vector<Eigen::Vector3d> points;
};

TestScene MakeScene(int rows, int cols, size_t num_points, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  TestScene scene;
  scene.camera = Camera::FromFieldOfView(800, 600, 60.0);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      const Eigen::Vector3d center(-45.0 + 90.0 * c / std::max(1, cols - 1), -30.0 + 60.0 * r / std::max(1, rows - 1),
                                   50.0 + 2.0 * uniform(rng));
      // Looking down (camera z = world -z), yaw by row, a few degrees of tilt.
      const Eigen::Matrix3d down = (Eigen::Matrix3d() << 1, 0, 0, 0, -1, 0, 0, 0, -1).finished();
      // Drawn z, y, x: the order GCC evaluated the three factors of one product in, which the
      // tolerances were set on (Clang draws x first; test_utils.h).
      const double tilt_z = 0.1 * uniform(rng), tilt_y = 0.1 * uniform(rng), tilt_x = 0.1 * uniform(rng);
      const Eigen::Matrix3d tilt = (Eigen::AngleAxisd(tilt_x, Eigen::Vector3d::UnitX()) *
                                    Eigen::AngleAxisd(tilt_y, Eigen::Vector3d::UnitY()) *
                                    Eigen::AngleAxisd(tilt_z, Eigen::Vector3d::UnitZ()))
                                       .toRotationMatrix();
      const Eigen::Matrix3d R = tilt * down;  // cam_from_world rotation
      scene.cam_from_world.emplace_back(Eigen::Quaterniond(R), -R * center);
    }
  }
  for (size_t k = 0; k < num_points; ++k) {
    const double x = 60.0 * uniform(rng), y = 45.0 * uniform(rng);
    scene.points.emplace_back(x, y, 6.0 * std::sin(0.1 * x) * std::cos(0.13 * y) + 6.0 * uniform(rng));
  }
  return scene;
}

// Keypoints (projections + noise) and matches of every pair that sees a point in common, with
// `outlier_fraction` of each pair's matches replaced by wrong ones.
void Observe(const TestScene& scene, double noise_px, double outlier_fraction, uint64_t seed,
             std::vector<MapperImage>* images, std::vector<PairMatches>* pairs,
             std::vector<std::vector<int>>* point_of_keypoint = nullptr) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const size_t n = scene.cam_from_world.size();
  images->assign(n, MapperImage{});
  std::vector<std::vector<int>> keypoint_of(n, std::vector<int>(scene.points.size(), -1));
  if (point_of_keypoint != nullptr) point_of_keypoint->assign(n, {});
  for (size_t i = 0; i < n; ++i) {
    for (size_t p = 0; p < scene.points.size(); ++p) {
      const Eigen::Vector3d in_cam = scene.cam_from_world[i] * scene.points[p];
      if (in_cam.z() <= 0) continue;
      const Eigen::Vector2d pixel = scene.camera.ImgFromCam(in_cam);
      if (pixel.x() < 0 || pixel.y() < 0 || pixel.x() > 799 || pixel.y() > 599) continue;
      keypoint_of[i][p] = static_cast<int>((*images)[i].keypoints.size());
      (*images)[i].keypoints.push_back(pixel + testing::Draw2(noise, rng));
      if (point_of_keypoint != nullptr) (*point_of_keypoint)[i].push_back(static_cast<int>(p));
    }
  }
  pairs->clear();
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) {
      PairMatches pair{static_cast<image_t>(i), static_cast<image_t>(j), {}};
      for (size_t p = 0; p < scene.points.size(); ++p) {
        if (keypoint_of[i][p] < 0 || keypoint_of[j][p] < 0) continue;
        uint32_t second = static_cast<uint32_t>(keypoint_of[j][p]);
        if (unit(rng) < outlier_fraction) second = static_cast<uint32_t>(rng() % (*images)[j].keypoints.size());
        pair.matches.emplace_back(static_cast<uint32_t>(keypoint_of[i][p]), second);
      }
      if (pair.matches.size() >= 30) pairs->push_back(std::move(pair));
    }
  }
}

// Rotation errors (degrees) and relative centre RMSE of registered cameras after a Sim(3)
// alignment to the truth.
PoseEvaluation Evaluate(const std::vector<Rigid3d>& estimate, const std::vector<bool>& registered,
                        const std::vector<Rigid3d>& truth) {
  Reconstruction reconstruction;
  std::vector<RegisteredImage> reference;
  for (size_t i = 0; i < truth.size(); ++i) {
    RegisteredImage image;
    image.image_id = static_cast<image_t>(i);
    image.cam_from_world = truth[i];
    reference.push_back(image);
    if (!registered[i]) continue;
    image.cam_from_world = estimate[i];
    reconstruction.images.push_back(image);
  }
  reconstruction.components.push_back({0, {0}, reconstruction.images.size()});
  return EvaluatePoses(reconstruction, reference);
}

// The tiny survey rendered into ROOT/ds with points every 5 m (texture enough for SIFT).
// SIFT for the rendered tiny survey's tests: 2,048 features (tau scales with them) match a quarter
// of the descriptor products of the default 4,096 and leave the tests' figures in bounds.
SiftMatcherOptions TinySift() {
  SiftMatcherOptions options;
  options.max_features = 2048;
  return options;
}

SyntheticSurvey RenderTiny(const fs::path& root) {
  SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  DatasetWriteOptions write;
  write.point_spacing = 5.0;
  survey.WriteDataset(root / "ds", write);
  return survey;
}

}  // namespace

namespace {
// Every keypoint of every image as an observation of its scene point.
std::vector<BundleObservation> BundleObservations(const std::vector<MapperImage>& images,
                                                  const std::vector<std::vector<int>>& point_of_keypoint) {
  std::vector<BundleObservation> observations;
  for (size_t i = 0; i < images.size(); ++i) {
    for (size_t k = 0; k < images[i].keypoints.size(); ++k) {
      observations.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(point_of_keypoint[i][k]),
                              images[i].keypoints[k]});
    }
  }
  return observations;
}
}  // namespace

TEST_CASE("tracks join pairwise matches and drop the images a component holds twice, or leave the conflicting match out") {
  std::vector<PairMatches> pairs = {
      {0, 1, {{0, 0}, {1, 1}, {2, 2}}},
      {1, 2, {{0, 5}, {1, 6}}},
      {0, 2, {{2, 7}, {3, 8}}},
      // Image 3 keypoint 4 joins the track of (0, 1) and also (0, 3): keypoints 1 and 4 of
      // image 3 end in the same component -> image 3 is dropped from it.
      {0, 3, {{1, 1}}},
      {1, 3, {{1, 4}}},
  };
  using Elements = std::set<std::vector<std::pair<image_t, uint32_t>>>;
  const auto as_set = [](const std::vector<std::vector<TrackElement>>& tracks) {
    Elements result;
    for (const auto& track : tracks) {
      std::vector<std::pair<image_t, uint32_t>> t;
      for (const TrackElement& e : track) t.emplace_back(e.image_id, e.keypoint);
      result.insert(t);
    }
    return result;
  };
  TrackStats stats;
  const Elements got = as_set(BuildTracks(pairs, 2, &stats));
  const Elements expected = {
      {{0, 0}, {1, 0}, {2, 5}},
      {{0, 1}, {1, 1}, {2, 6}},  // image 3 dropped (keypoints 1 and 4)
      {{0, 2}, {1, 2}, {2, 7}},
      {{0, 3}, {2, 8}},
  };
  REQUIRE(got == expected);
  REQUIRE(stats.inconsistent_tracks == 1);
  REQUIRE(stats.dropped_observations == 2);
  REQUIRE(stats.tracks == 4);
  REQUIRE(BuildTracks(pairs, 3).size() == 3);
  REQUIRE_THROWS_AS(BuildTracks({{1, 1, {{0, 1}}}}), std::invalid_argument);

  // Conflict-free (the global refinement's): pairs with the most matches first, and the match
  // that would put keypoint 4 of image 3 beside its keypoint 1 is left out, not image 3.
  TrackStats free_stats;
  const Elements conflict_free_got = as_set(BuildTracks(pairs, 2, &free_stats, true));
  const Elements conflict_free = {
      {{0, 0}, {1, 0}, {2, 5}},
      {{0, 1}, {1, 1}, {2, 6}, {3, 1}},  // (0, 3) came first; (1, 3) would add keypoint 4
      {{0, 2}, {1, 2}, {2, 7}},
      {{0, 3}, {2, 8}},
  };
  CHECK(conflict_free_got == conflict_free);
  CHECK(free_stats.conflicting_matches == 1);
  CHECK(free_stats.inconsistent_tracks == 0);
  CHECK(free_stats.dropped_observations == 0);
  CHECK(free_stats.tracks == 4);
  CHECK(free_stats.observations == stats.observations);
}

TEST_CASE("tracks come out in the order of their first observation, whatever the order of the unions") {
  // Observations in order of appearance: (0,0) (1,0) (0,1) (1,1) (2,0) (3,0) (4,0). The last pair
  // joins the track of (0,0) into the larger one of (2,0), which was started after (0,1)'s.
  const std::vector<PairMatches> pairs = {
      {0, 1, {{0, 0}, {1, 1}}},
      {2, 3, {{0, 0}}},
      {3, 4, {{0, 0}}},
      {1, 2, {{0, 0}}},
  };
  std::vector<std::vector<std::pair<image_t, uint32_t>>> got;
  for (const auto& track : BuildTracks(pairs, 2)) {
    got.emplace_back();
    for (const TrackElement& e : track) got.back().emplace_back(e.image_id, e.keypoint);
  }
  const std::vector<std::vector<std::pair<image_t, uint32_t>>> expected = {
      {{0, 0}, {1, 0}, {2, 0}, {3, 0}, {4, 0}},
      {{0, 1}, {1, 1}},
  };
  REQUIRE(got == expected);
}

TEST_CASE("bundle adjustment recovers poses, points and the focal length from a perturbed start") {
  // Exact observations: the truth is recovered; 0.3 px noise: within what the noise allows.
  const double noise_px = GENERATE(0.0, 0.3);
  CAPTURE(noise_px);
  const TestScene scene = MakeScene(3, 4, 1500, 3);
  std::vector<MapperImage> images;
  std::vector<PairMatches> pairs;
  std::vector<std::vector<int>> point_of_keypoint;
  Observe(scene, noise_px, 0.0, 4, &images, &pairs, &point_of_keypoint);
  const std::vector<BundleObservation> observations = BundleObservations(images, point_of_keypoint);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<Rigid3d> poses = scene.cam_from_world;
  for (size_t i = 2; i < poses.size(); ++i) {  // 0 fixed, 1 fixes the scale
    poses[i].rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.03, testing::Draw3(normal, rng).normalized())) * poses[i].rotation;
    poses[i].translation += 1.0 * testing::Draw3(normal, rng);
  }
  std::vector<Eigen::Vector3d> points = scene.points;
  for (Eigen::Vector3d& p : points) p += 0.3 * testing::Draw3(normal, rng);
  std::vector<Camera> cameras = {scene.camera};
  cameras[0].fx *= 1.05;
  cameras[0].fy *= 1.05;
  BundleAdjustmentOptions options;
  options.refine_distortion = false;
  BundleAdjustmentGauge gauge;
  gauge.constant_poses = {0};
  gauge.scale_image = 1;
  const BundleAdjustmentSummary summary =
      BundleAdjust(observations, std::vector<uint32_t>(poses.size(), 0), &cameras, &poses, &points, options, gauge);
  CAPTURE(summary.initial_rmse_px, summary.final_rmse_px, summary.iterations, cameras[0].fx);
  REQUIRE(summary.usable);
  REQUIRE(summary.initial_rmse_px > 10.0);
  REQUIRE(summary.final_rmse_px < noise_px + 1e-4);
  // Nadir views over shallow relief tie focal length and altitude together: within 1% with noise.
  REQUIRE(cameras[0].fx == Approx(scene.camera.fx).epsilon(noise_px > 0 ? 0.01 : 1e-5));
  REQUIRE(cameras[0].cx == scene.camera.cx);  // principal point not refined by default
  const PoseEvaluation evaluation = Evaluate(poses, std::vector<bool>(poses.size(), true), scene.cam_from_world);
  CAPTURE(evaluation.rotation_error_max_deg, evaluation.ate_max);
  REQUIRE(evaluation.rotation_error_max_deg < (noise_px > 0 ? 0.15 : 1e-4));  // from ~1.7 degrees
  REQUIRE(evaluation.ate_max < (noise_px > 0 ? 0.1 : 1e-4));                   // metres, from ~1.7 m
  // Bad input is rejected.
  std::vector<BundleObservation> bad = {{0, static_cast<uint32_t>(points.size()), {0, 0}}};
  REQUIRE_THROWS_AS(BundleAdjust(bad, std::vector<uint32_t>(poses.size(), 0), &cameras, &poses, &points, options),
                    std::invalid_argument);
  for (const BundlePositionPrior& prior : {BundlePositionPrior{99, {0, 0, 0}, {1, 1, 1}},
                                           BundlePositionPrior{0, {NAN, 0, 0}, {1, 1, 1}},
                                           BundlePositionPrior{0, {0, 0, 0}, {1, 0, 1}}}) {
    REQUIRE_THROWS_AS(BundleAdjust(observations, std::vector<uint32_t>(poses.size(), 0), &cameras, &poses, &points,
                                   options, gauge, {prior}),
                      std::invalid_argument);
  }
}

TEST_CASE("bundle adjustment: the direct sparse and the iterative Schur solvers reach the same adjustment") {
  // 36 poses: SPARSE_SCHUR by default; with max_direct_sparse_poses below that, ITERATIVE_SCHUR
  // (what a survey of more than 1,000 images gets: the explicit reduced camera system, at most
  // max_linear_solver_iterations conjugate-gradient steps). Both recover the truth from the same start.
  const TestScene scene = MakeScene(6, 6, 3000, 7);
  std::vector<MapperImage> images;
  std::vector<PairMatches> pairs;
  std::vector<std::vector<int>> point_of_keypoint;
  Observe(scene, 0.0, 0.0, 8, &images, &pairs, &point_of_keypoint);
  const std::vector<BundleObservation> observations = BundleObservations(images, point_of_keypoint);
  std::mt19937_64 rng(9);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<Rigid3d> start = scene.cam_from_world;
  for (size_t i = 2; i < start.size(); ++i) {
    start[i].rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.02, testing::Draw3(normal, rng).normalized())) * start[i].rotation;
    start[i].translation += 0.5 * testing::Draw3(normal, rng);
  }
  std::vector<Eigen::Vector3d> start_points = scene.points;
  for (Eigen::Vector3d& p : start_points) p += 0.2 * testing::Draw3(normal, rng);
  BundleAdjustmentGauge gauge;
  gauge.constant_poses = {0};
  gauge.scale_image = 1;
  const int limit = GENERATE(1000, 10);
  CAPTURE(limit);
  BundleAdjustmentOptions options;
  options.refine_distortion = false;
  options.max_direct_sparse_poses = limit;
  std::vector<Rigid3d> poses = start;
  std::vector<Eigen::Vector3d> points = start_points;
  std::vector<Camera> cameras = {scene.camera};
  const BundleAdjustmentSummary summary =
      BundleAdjust(observations, std::vector<uint32_t>(poses.size(), 0), &cameras, &poses, &points, options, gauge);
  CAPTURE(summary.linear_solver, summary.initial_rmse_px, summary.final_rmse_px, summary.iterations);
  REQUIRE(summary.linear_solver == (limit == 1000 ? "SPARSE_SCHUR" : "ITERATIVE_SCHUR"));
  REQUIRE(summary.usable);
  REQUIRE(summary.initial_rmse_px > 5.0);
  REQUIRE(summary.final_rmse_px < 1e-3);
  const PoseEvaluation evaluation = Evaluate(poses, std::vector<bool>(poses.size(), true), scene.cam_from_world);
  CAPTURE(evaluation.rotation_error_max_deg, evaluation.ate_max);
  REQUIRE(evaluation.rotation_error_max_deg < 1e-3);
  REQUIRE(evaluation.ate_max < 1e-3);
  if (limit == 10) {
    // One conjugate-gradient step per solve never converges. With the explicit reduced system
    // Ceres then does not back-substitute the points, and the steps of the cameras alone are
    // invalid whenever they do not lower the model cost; the implicit form takes every inexact
    // step whole.
    options.max_linear_solver_iterations = 1;
    options.max_iterations = 20;
    std::map<bool, BundleAdjustmentSummary> capped;
    for (const bool explicit_schur : {true, false}) {
      options.explicit_schur_complement = explicit_schur;
      std::vector<Rigid3d> capped_poses = start;
      std::vector<Eigen::Vector3d> capped_points = start_points;
      std::vector<Camera> capped_cameras = {scene.camera};
      capped[explicit_schur] = BundleAdjust(observations, std::vector<uint32_t>(poses.size(), 0), &capped_cameras,
                                            &capped_poses, &capped_points, options, gauge);
    }
    CAPTURE(capped[true].invalid_steps, capped[true].final_rmse_px, capped[false].invalid_steps,
            capped[false].final_rmse_px, capped[false].initial_rmse_px);
    REQUIRE(capped[true].invalid_steps > 0);
    REQUIRE(capped[false].usable);
    REQUIRE(capped[false].invalid_steps == 0);
    REQUIRE(capped[false].final_rmse_px < capped[true].final_rmse_px);
    options.max_linear_solver_iterations = 200;
    options.max_iterations = BundleAdjustmentOptions().max_iterations;
    options.explicit_schur_complement = true;
  }
  options.max_direct_sparse_poses = -1;
  REQUIRE_THROWS_WITH(options.Check(), Catch::Contains("max_direct_sparse_poses"));
  options.max_direct_sparse_poses = limit;
  options.max_linear_solver_iterations = 0;
  REQUIRE_THROWS_WITH(options.Check(), Catch::Contains("max_linear_solver_iterations"));
  options.max_linear_solver_iterations = 200;
  options.max_consecutive_invalid_steps = 0;
  REQUIRE_THROWS_WITH(options.Check(), Catch::Contains("max_consecutive_invalid_steps"));
}

TEST_CASE("bundle adjustment: position priors alone hold the gauge, and the fit reports them") {
  const TestScene scene = MakeScene(3, 4, 1500, 3);
  std::vector<MapperImage> images;
  std::vector<PairMatches> pairs;
  std::vector<std::vector<int>> point_of_keypoint;
  Observe(scene, 0.0, 0.0, 4, &images, &pairs, &point_of_keypoint);
  const std::vector<BundleObservation> observations = BundleObservations(images, point_of_keypoint);
  // Every pose and point moved by one similarity (no gauge held): exact priors on the true centres
  // bring them back; the reprojection error stays zero throughout.
  const Sim3d moved(1.2, Eigen::Quaterniond(Eigen::AngleAxisd(0.1, Eigen::Vector3d(1, 2, 3).normalized())),
                    Eigen::Vector3d(2, -1, 0.5));
  std::vector<Rigid3d> poses;
  std::vector<BundlePositionPrior> priors;
  for (size_t i = 0; i < scene.cam_from_world.size(); ++i) {
    const Rigid3d& truth = scene.cam_from_world[i];
    const Eigen::Vector3d center = moved * truth.Inverse().translation;
    const Eigen::Quaterniond rotation = truth.rotation * moved.rotation.conjugate();
    poses.emplace_back(rotation, -(rotation * center));
    priors.push_back({static_cast<uint32_t>(i), truth.Inverse().translation, Eigen::Vector3d(0.5, 0.5, 1.0)});
  }
  std::vector<Eigen::Vector3d> points;
  for (const Eigen::Vector3d& p : scene.points) points.push_back(moved * p);
  std::vector<Camera> cameras = {scene.camera};
  BundleAdjustmentOptions options;
  options.refine_focal = options.refine_distortion = false;
  const BundleAdjustmentSummary summary = BundleAdjust(
      observations, std::vector<uint32_t>(poses.size(), 0), &cameras, &poses, &points, options, {}, priors);
  REQUIRE(summary.usable);
  CHECK(summary.priors == priors.size());
  CHECK(summary.initial_rmse_px < 1e-6);  // the similarity leaves the images as they were
  CHECK(summary.initial_prior_rmse > 1.0);
  CHECK(summary.final_prior_rmse < 1e-3);
  CHECK(summary.final_rmse_px < 1e-3);
  for (size_t i = 0; i < poses.size(); ++i) {
    CHECK((poses[i].Inverse().translation - scene.cam_from_world[i].Inverse().translation).norm() < 1e-3);
  }
}

TEST_CASE("the focal length that makes F essential is the true one") {
  const TestScene scene = MakeScene(1, 2, 10, 7);
  const Eigen::Matrix3d K = scene.camera.K();
  const Rigid3d second_from_first = scene.cam_from_world[1] * scene.cam_from_world[0].Inverse();
  const Eigen::Vector3d t = second_from_first.translation;
  Eigen::Matrix3d t_cross;
  t_cross << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
  const Eigen::Matrix3d E = t_cross * second_from_first.rotation.toRotationMatrix();
  const Eigen::Matrix3d F = K.inverse().transpose() * E * K.inverse();
  const double f = FocalFromFundamental(F, Eigen::Vector2d(scene.camera.cx, scene.camera.cy), 200, 3000);
  REQUIRE(f == Approx(scene.camera.fx).epsilon(0.01));
  REQUIRE_THROWS_AS(FocalFromFundamental(F, Eigen::Vector2d(0, 0), 100, 50), std::invalid_argument);
}

TEST_CASE("incremental mapping registers a survey with outliers and an unknown focal length") {
  const TestScene scene = MakeScene(4, 6, 5000, 11);
  std::vector<MapperImage> images;
  std::vector<PairMatches> pairs;
  Observe(scene, 0.5, 0.05, 12, &images, &pairs);
  Camera guess = scene.camera;
  guess.fx = guess.fy = kDefaultFocalFactor * 800;  // the default guess, 30% too long
  const MapperResult result = ReconstructIncrementally(images, {{guess, false}}, pairs);
  const PoseEvaluation evaluation = Evaluate(result.cam_from_world, result.registered, scene.cam_from_world);
  CAPTURE(result.NumRegistered(), result.points.size(), result.mean_reprojection_error_px, result.cameras[0].fx,
          evaluation.rotation_error_max_deg, evaluation.ate_rmse);
  REQUIRE(result.NumRegistered() >= 0.95 * images.size());
  REQUIRE(evaluation.rotation_error_max_deg < 0.5);
  REQUIRE(evaluation.ate_rmse < 0.01 * 90.0);  // 1% of the survey's extent
  REQUIRE(result.cameras[0].fx == Approx(scene.camera.fx).epsilon(0.01));
  REQUIRE(result.mean_reprojection_error_px < 1.0);
  REQUIRE(result.points.size() > 2000);
  for (const MapperPoint& point : result.points) {
    REQUIRE(point.observations.size() >= 2);
    REQUIRE(point.max_angle_deg >= 1.5);
    for (double e : point.errors_px) REQUIRE(e <= 4.0);
  }
}

TEST_CASE("an image whose matches see few triangulated points registers from its pair") {
  // A 3 x 4 survey; image 11 is matched to image 10 only, and of their common points only 20 are
  // matched anywhere else (a strip end: it sees what no other image sees). PnP needs 30 points.
  const TestScene scene = MakeScene(3, 4, 4000, 21);
  std::vector<MapperImage> images;
  std::vector<PairMatches> pairs;
  Observe(scene, 0.5, 0.0, 22, &images, &pairs);
  const image_t lone = 11, partner = 10;
  const auto it = std::find_if(pairs.begin(), pairs.end(),
                               [&](const PairMatches& p) { return p.image_id1 == partner && p.image_id2 == lone; });
  REQUIRE(it != pairs.end());
  REQUIRE(it->matches.size() > 100);
  std::set<uint32_t> private_keypoints;  // of the partner, matched to the lone image only
  for (size_t m = 20; m < it->matches.size(); ++m) private_keypoints.insert(it->matches[m].first);
  std::vector<PairMatches> kept;
  for (PairMatches& pair : pairs) {
    const bool with_lone = pair.image_id1 == lone || pair.image_id2 == lone;
    if (with_lone && !(pair.image_id1 == partner && pair.image_id2 == lone)) continue;
    if (!with_lone && (pair.image_id1 == partner || pair.image_id2 == partner)) {
      const bool first = pair.image_id1 == partner;
      pair.matches.erase(std::remove_if(pair.matches.begin(), pair.matches.end(),
                                        [&](const auto& m) { return private_keypoints.count(first ? m.first : m.second); }),
                         pair.matches.end());
    }
    kept.push_back(std::move(pair));
  }
  const std::vector<MapperCamera> cameras = {{scene.camera, true}};
  MapperOptions options;
  options.min_two_view_inliers = 0;
  const MapperResult without = ReconstructIncrementally(images, cameras, kept, options);
  REQUIRE_FALSE(without.registered[lone]);
  REQUIRE(without.NumRegistered() == images.size() - 1);
  options.min_two_view_points = 21;  // more than it sees: still out
  options.min_two_view_inliers = 50;
  REQUIRE_FALSE(ReconstructIncrementally(images, cameras, kept, options).registered[lone]);

  options.min_two_view_points = 6;
  const MapperResult with = ReconstructIncrementally(images, cameras, kept, options);
  REQUIRE(with.registered[lone]);
  REQUIRE(with.NumRegistered() == images.size());
  const PoseEvaluation evaluation = Evaluate(with.cam_from_world, with.registered, scene.cam_from_world);
  CAPTURE(evaluation.rotation_error_max_deg, evaluation.ate_rmse);
  REQUIRE(evaluation.rotation_error_max_deg < 0.5);
  REQUIRE(evaluation.ate_rmse < 0.01 * 90.0);
  // Its private points are triangulated once it is placed.
  size_t seen = 0;
  for (const MapperPoint& point : with.points) {
    for (const TrackElement& element : point.observations) seen += element.image_id == lone;
  }
  REQUIRE(seen > 50);
  options.min_two_view_inliers = 7;
  REQUIRE_THROWS_WITH(ReconstructIncrementally(images, cameras, kept, options), Catch::Contains("min_two_view_inliers"));
}

TEST_CASE("degenerate chunks give a reported failure: identical views, no matches") {
  TestScene scene = MakeScene(1, 4, 800, 13);
  for (Rigid3d& pose : scene.cam_from_world) pose = scene.cam_from_world[0];  // four identical images
  std::vector<MapperImage> images;
  std::vector<PairMatches> pairs;
  Observe(scene, 0.0, 0.0, 14, &images, &pairs);
  REQUIRE(!pairs.empty());
  REQUIRE_THROWS_WITH(ReconstructIncrementally(images, {{scene.camera, true}}, pairs),
                      Catch::Contains("no initial pair") && Catch::Contains("triangulation angle"));
  REQUIRE_THROWS_WITH(ReconstructIncrementally(images, {{scene.camera, true}}, {}),
                      Catch::Contains("no initial pair") && Catch::Contains("matches"));
  // A match outside the keypoints is bad input.
  REQUIRE_THROWS_AS(ReconstructIncrementally(images, {{scene.camera, true}}, {{0, 1, {{100000, 0}}}}),
                    std::invalid_argument);
}

TEST_CASE("initial cameras from priors: pixels, sensor width, 35 mm equivalent, default") {
  IntrinsicsPrior prior;
  FocalSource source;
  Camera camera = CameraFromPrior(prior, 1800, 1350, kDefaultFocalFactor, &source);
  REQUIRE(source == FocalSource::kDefault);
  REQUIRE(camera.fx == Approx(1.2 * 1800));
  REQUIRE(camera.cx == Approx(899.5));
  prior.focal_35mm = 20;
  camera = CameraFromPrior(prior, 2000, 1125, kDefaultFocalFactor, &source);
  REQUIRE(source == FocalSource::kEquivalent35mm);
  REQUIRE(camera.fx == Approx(20.0 / 36.0 * 2000));
  prior.focal_mm = 4.3;
  prior.sensor_width_mm = 6.2;
  camera = CameraFromPrior(prior, 1800, 1350, kDefaultFocalFactor, &source);
  REQUIRE(source == FocalSource::kSensorWidth);
  REQUIRE(camera.fx == Approx(4.3 / 6.2 * 1800));
  prior.fx = 1275;
  prior.cx = 901;  // COLMAP's convention, as manifests give it: 0.5 px less for the camera
  camera = CameraFromPrior(prior, 1800, 1350, kDefaultFocalFactor, &source);
  REQUIRE(source == FocalSource::kPixels);
  REQUIRE(camera.fx == 1275);
  REQUIRE(camera.fy == 1275);
  REQUIRE(camera.convention == PixelConvention::kIntegerCenters);
  REQUIRE(camera.cx == 900.5);
  REQUIRE(camera.cy == Approx(674.5));
  prior.cy = 676;
  REQUIRE(CameraFromPrior(prior, 1800, 1350).cy == 675.5);
  // A synthetic survey's manifest intrinsics give its true camera.
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  const ImageCollection collection = survey.Collection("unused");
  const ImageInfo& info = collection.Image(0);
  const Camera truth = survey.camera().WithConvention(PixelConvention::kIntegerCenters);
  const Camera from_manifest = CameraFromPrior(info.intrinsics, truth.width, truth.height);
  REQUIRE(from_manifest.cx == Approx(truth.cx).margin(1e-9));
  REQUIRE(from_manifest.cy == Approx(truth.cy).margin(1e-9));
  REQUIRE(from_manifest.fx == Approx(truth.fx).margin(1e-9));
  REQUIRE_THROWS_AS(CameraFromPrior(prior, 0, 10), std::invalid_argument);
}

// The backbone on real pixels: the tiny survey rendered, its proximity graph, one chunk of all
// 67 images reconstructed from SIFT matches and aligned to ground truth.
TEST_CASE("the classical backbone reconstructs the rendered tiny survey") {
  const fs::path root = testing::FreshTempDir("classical_tiny");
  const SyntheticSurvey survey = RenderTiny(root);
  const ImageCollection images = ImageCollection::FromDataset(root / "ds");
  const SiftMatcher matcher(TinySift());
  const FeatureStore store(root / "features", matcher);
  const VladRetriever retriever(store);
  const GraphBuildResult graph = BuildProximityGraph(images, store, matcher, &retriever);
  Chunk chunk;
  chunk.chunk_id = 4;
  for (image_t i = 0; i < images.NumImages(); ++i) chunk.members.push_back(i);
  chunk.core_images = chunk.members;
  ClassicalBackbone backbone(store, matcher, graph);
  const ChunkPrediction prediction = backbone.Predict(images, chunk);
  REQUIRE_NOTHROW(CheckPredictionForChunk(prediction, chunk));
  REQUIRE(prediction.backbone == "classical");
  REQUIRE(prediction.confidence_kind == ConfidenceKind::kClassical);
  const ClassicalChunkReport& report = backbone.last_report();
  CAPTURE(report.registered, report.points, report.mean_reprojection_error_px, report.new_pairs_tried,
          report.new_pairs_verified, report.seconds_total);
  REQUIRE(report.registered >= 0.95 * images.NumImages());

  std::vector<Rigid3d> estimate, truth;
  std::vector<bool> registered;
  const std::vector<RegisteredImage> reference = survey.GroundTruth(images);
  for (const ImagePrediction& image : prediction.images) {
    estimate.push_back(image.cam_from_chunk);
    registered.push_back(image.registered);
    truth.push_back(reference[image.image_id].cam_from_world);
  }
  const PoseEvaluation evaluation = Evaluate(estimate, registered, truth);
  CAPTURE(evaluation.rotation_error_mean_deg, evaluation.rotation_error_max_deg, evaluation.ate_rmse);
  REQUIRE(evaluation.rotation_error_max_deg < 0.5);
  // Sparse samples: keypoint ids index the stored features, and each sample lies on the
  // keypoint's ray (its pixel is within the reprojection limit of the detected keypoint).
  size_t samples = 0;
  for (const ImagePrediction& image : prediction.images) {
    if (!image.registered) {
      REQUIRE(image.keypoints.empty());
      continue;
    }
    REQUIRE(!image.IsDense());
    const ImageFeatures features = store.Get(images, image.image_id);
    for (const KeypointSample& sample : image.keypoints) {
      REQUIRE(sample.keypoint_id < features.size());
      const Eigen::Vector2d keypoint = features.keypoints.row(sample.keypoint_id).transpose().cast<double>();
      REQUIRE((Eigen::Vector2d(sample.u, sample.v) - keypoint).norm() < 4.5);
      REQUIRE(sample.confidence > 0);
      ++samples;
    }
  }
  REQUIRE(samples == report.observations);
  REQUIRE(samples > 10000);
  // Two overlapping chunks on two CPU workers (one backbone each, sharing store, matcher and
  // graph): both reconstruct, and the images they share carry samples of the same keypoints, so
  // the merge aligns them on exactly corresponding points.
  Chunk first, second;
  first.chunk_id = 0;
  second.chunk_id = 1;
  for (image_t i = 0; i < 40; ++i) first.members.push_back(i);
  for (image_t i = 27; i < images.NumImages(); ++i) second.members.push_back(i);
  first.core_images.assign(first.members.begin(), first.members.begin() + 34);
  second.core_images.assign(second.members.begin() + 7, second.members.end());
  ClassicalBackbone worker1(store, matcher, graph), worker2(store, matcher, graph);
  const ChunkRunResult run = ChunkScheduler({&worker1, &worker2}).Run(images, {first, second});
  REQUIRE(run.predictions.size() == 2);
  REQUIRE(run.failed.empty());
  const ChunkPrediction& a = run.predictions[0];  // chunk order
  const ChunkPrediction& b = run.predictions[1];
  REQUIRE((a.chunk_id == 0 && b.chunk_id == 1));
  REQUIRE(a.NumRegistered() >= 38);
  REQUIRE(b.NumRegistered() >= 38);
  size_t shared = 0;
  for (image_t i = 27; i < 40; ++i) {
    const ImagePrediction *pa = a.FindImage(i), *pb = b.FindImage(i);
    REQUIRE(pa != nullptr);
    REQUIRE(pb != nullptr);
    std::set<uint32_t> ids;
    for (const KeypointSample& sample : pa->keypoints) ids.insert(sample.keypoint_id);
    for (const KeypointSample& sample : pb->keypoints) shared += ids.count(sample.keypoint_id);
  }
  CAPTURE(shared);
  REQUIRE(shared > 2000);

  // The prediction survives its file.
  prediction.Save(root / "chunk.pred");
  const ChunkPrediction loaded = ChunkPrediction::Load(root / "chunk.pred");
  REQUIRE(loaded.images.size() == prediction.images.size());
  REQUIRE(loaded.images[10].keypoints.size() == prediction.images[10].keypoints.size());
}

TEST_CASE("the classical backbone reports a chunk without matches as a failure") {
  const fs::path root = testing::FreshTempDir("classical_empty");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  survey.WriteDataset(root / "ds");
  const ImageCollection images = ImageCollection::FromDataset(root / "ds");
  const SiftMatcher matcher;
  const FeatureStore store(root / "features", matcher);
  GraphBuildResult graph;  // no edges, no matches
  graph.graph = ProximityGraph(images.NumImages());
  ClassicalBackboneOptions options;
  options.verify_new_pairs = false;
  options.bridge_pairs_per_image = 0;
  ClassicalBackbone backbone(store, matcher, graph, options);
  Chunk chunk;
  chunk.chunk_id = 0;
  chunk.members = {0, 1, 2};
  chunk.core_images = chunk.members;
  REQUIRE_THROWS_WITH(backbone.Predict(images, chunk), Catch::Contains("chunk 0") && Catch::Contains("no initial pair"));
  // With bridging, the three unconnected neighbours are verified against each other (GPS
  // nearest) and the chunk is reconstructed.
  options.bridge_pairs_per_image = 3;
  options.mapper.min_init_inliers = 50;
  ClassicalBackbone bridging(store, matcher, graph, options);
  const ChunkPrediction prediction = bridging.Predict(images, chunk);
  CAPTURE(bridging.last_report().match_components, bridging.last_report().bridge_pairs);
  REQUIRE(bridging.last_report().match_components == 3);
  REQUIRE(bridging.last_report().bridge_pairs >= 2);
  REQUIRE(prediction.NumRegistered() == 3);
}

TEST_CASE("an image the graph ties only by rejected pairs registers through weak pairs") {
  const fs::path root = testing::FreshTempDir("classical_weak");
  const SyntheticSurvey survey = RenderTiny(root);
  const ImageCollection images = ImageCollection::FromDataset(root / "ds");
  const SiftMatcher matcher(TinySift());
  const FeatureStore store(root / "features", matcher);
  const GraphBuildResult full = BuildProximityGraph(images, store, matcher, nullptr);
  // The same graph with the edges of one image turned down (as if their w_ij fell below tau):
  // their attempts stay, their edges and inliers go.
  const image_t weak = 12;
  GraphBuildResult graph;
  graph.attempts = full.attempts;
  graph.graph = ProximityGraph(full.graph.NumImages());
  for (const ProximityEdge& edge : full.graph.edges()) {
    if (edge.image_id1 == weak || edge.image_id2 == weak) continue;
    graph.graph.AddEdge(edge);
    graph.inlier_matches[PairKey(edge.image_id1, edge.image_id2)] =
        full.inlier_matches.at(PairKey(edge.image_id1, edge.image_id2));
  }
  size_t strong_attempts = 0;
  for (const PairAttempt& attempt : graph.attempts) {
    if ((attempt.image_id1 == weak || attempt.image_id2 == weak) && attempt.num_inliers >= 30 &&
        std::max(attempt.image_id1, attempt.image_id2) < 30) {
      ++strong_attempts;
    }
  }
  REQUIRE(strong_attempts >= 2);
  Chunk chunk;
  chunk.chunk_id = 0;
  for (image_t i = 0; i < 30; ++i) chunk.members.push_back(i);
  chunk.core_images = chunk.members;
  const std::vector<RegisteredImage> reference = survey.GroundTruth(images);
  const auto predict = [&](const ClassicalBackboneOptions& options, ClassicalChunkReport* report) {
    ClassicalBackbone backbone(store, matcher, graph, options);
    ChunkPrediction prediction = backbone.Predict(images, chunk);
    *report = backbone.last_report();
    return prediction;
  };
  ClassicalBackboneOptions options;
  options.verify_new_pairs = false;  // only the weak pairs may tie the image back
  options.bridge_pairs_per_image = 0;
  options.weak_image_pairs = 0;
  ClassicalChunkReport report;
  const ChunkPrediction without = predict(options, &report);
  REQUIRE(report.weak_pairs == 0);
  REQUIRE_FALSE(without.FindImage(weak)->registered);
  REQUIRE(without.NumRegistered() >= 27);
  // A bar above every attempt's inliers changes nothing.
  options.weak_image_pairs = 3;
  options.weak_pair_min_inliers = 100000;
  REQUIRE_FALSE(predict(options, &report).FindImage(weak)->registered);
  REQUIRE(report.weak_pairs == 0);

  options.weak_pair_min_inliers = 30;
  const ChunkPrediction with = predict(options, &report);
  CAPTURE(report.weak_pairs, report.new_pairs_tried, report.registered);
  REQUIRE(report.weak_pairs >= 2);
  REQUIRE(with.FindImage(weak)->registered);
  std::vector<Rigid3d> estimate, truth;
  std::vector<bool> registered;
  for (const ImagePrediction& image : with.images) {
    estimate.push_back(image.cam_from_chunk);
    registered.push_back(image.registered);
    truth.push_back(reference[image.image_id].cam_from_world);
  }
  const PoseEvaluation evaluation = Evaluate(estimate, registered, truth);
  CAPTURE(evaluation.rotation_error_mean_deg, evaluation.rotation_error_max_deg);
  // TinySift's few features leave this 30-image chunk at ~0.25 degrees mean, up to ~0.5 (0.504
  // with the quantized AVX-512BW search, below 0.5 with the float one); an image placed through
  // wrong weak pairs would be degrees off.
  REQUIRE(evaluation.rotation_error_mean_deg < 0.35);
  REQUIRE(evaluation.rotation_error_max_deg < 0.75);

  options.weak_pair_min_inliers = 7;
  REQUIRE_THROWS_WITH(ClassicalBackbone(store, matcher, graph, options), Catch::Contains("weak_pair_min_inliers"));
}
