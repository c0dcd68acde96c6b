#include <algorithm>
#include <atomic>
#include <cmath>
#include <map>
#include <random>
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/estimators/sim3_solver.h"
#include "g3ar/eval/metrics.h"
#include "g3ar/features/sift_matcher.h"
#include "g3ar/refine/global_refinement.h"
#include "test_utils.h"

namespace g3ar {
namespace {

using Keypoints = Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor>;

// A nadir block over hilly ground (+-10 m): a 4 x 6 grid of cameras whose rows fly at 45, 60, 75
// and 60 m (one flying height would leave the focal length and the height nearly
// interchangeable, the flat-nadir ambiguity), every point
// projected with pixel noise into each camera that sees it; keypoint k of an image is its k-th
// visible point, and every pair of images sharing points gets those as matches.
struct Scene {
  std::vector<Rigid3d> truth;
  Camera camera;
  std::vector<Keypoints> keypoints;
  std::vector<std::vector<int>> point_of_keypoint;
  PairInlierMatches matches;
  ImageCollection images;
  std::vector<Eigen::Vector3d> points;  // the ground

  explicit Scene(double pixel_noise, uint32_t seed = 7, double k2 = 0) {
    camera = Camera::FromFieldOfView(800, 600, 70.0);
    camera.k1 = -0.05;
    camera.k2 = k2;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> uniform(-1, 1);
    std::normal_distribution<double> noise(0, pixel_noise);
    for (int k = 0; k < 3000; ++k) {
      const double x = 70 * uniform(rng) + 20, y = 50 * uniform(rng) + 15;
      points.emplace_back(x, y, 10 * std::sin(x / 15) * std::cos(y / 11));
    }
    // Camera looking down (-z world): camera axes x = world x, y = -world y, z = -world z.
    const Eigen::Matrix3d R = Eigen::Vector3d(1, -1, -1).asDiagonal();
    for (int row = 0; row < 4; ++row) {
      for (int col = 0; col < 6; ++col) {
        const Eigen::Vector3d center(col * 8.0, row * 10.0, 60.0 + (row == 0 ? -15.0 : row == 2 ? 15.0 : 0.0));
        truth.emplace_back(Eigen::Quaterniond(R), -R * center);
      }
    }
    keypoints.resize(truth.size());
    point_of_keypoint.resize(truth.size());
    std::vector<std::unordered_map<int, uint32_t>> keypoint_of_point(truth.size());
    for (size_t i = 0; i < truth.size(); ++i) {
      std::vector<Eigen::Vector2f> seen;
      for (size_t p = 0; p < points.size(); ++p) {
        const Eigen::Vector3d in_cam = truth[i] * points[p];
        const Eigen::Vector2d pixel = camera.ImgFromCam(in_cam);
        if (pixel.x() < 0 || pixel.y() < 0 || pixel.x() > 799 || pixel.y() > 599) continue;
        keypoint_of_point[i].emplace(static_cast<int>(p), static_cast<uint32_t>(seen.size()));
        point_of_keypoint[i].push_back(static_cast<int>(p));
        const Eigen::Vector2d error = testing::Draw2(noise, rng);
        seen.emplace_back(static_cast<float>(pixel.x() + error.x()), static_cast<float>(pixel.y() + error.y()));
      }
      keypoints[i].resize(static_cast<Eigen::Index>(seen.size()), 2);
      for (size_t k = 0; k < seen.size(); ++k) keypoints[i].row(static_cast<Eigen::Index>(k)) = seen[k].transpose();
    }
    for (image_t a = 0; a < truth.size(); ++a) {
      for (image_t b = a + 1; b < truth.size(); ++b) {
        std::vector<std::pair<uint32_t, uint32_t>> list;
        for (const auto& [p, ka] : keypoint_of_point[a]) {
          const auto it = keypoint_of_point[b].find(p);
          if (it != keypoint_of_point[b].end()) list.emplace_back(ka, it->second);
        }
        std::sort(list.begin(), list.end());
        if (list.size() >= 20) matches.emplace(PairKey(a, b), std::move(list));
      }
    }
    images = ImageCollection::FromImages(testing::OneFlightImages(static_cast<int>(truth.size())), {"strip"});
  }

  KeypointSource Source() const {
    return [this](image_t id) { return keypoints.at(id); };
  }

  // Features for pose-guided matching: each keypoint's descriptor is its point's (random, unit
  // norm, 32 values) with a little noise, so matching finds the true correspondences.
  FeatureAccess Features(const Matcher& matcher) {
    if (descriptors.empty()) {
      std::mt19937 rng(99);
      std::normal_distribution<float> normal(0, 1);
      for (size_t i = 0; i < keypoints.size(); ++i) {
        ImageFeatures features;
        features.width = camera.width;
        features.height = camera.height;
        features.keypoints = keypoints[i];
        features.scales = Eigen::VectorXf::Constant(keypoints[i].rows(), 2.0f);
        features.descriptors.resize(keypoints[i].rows(), 32);
        for (Eigen::Index k = 0; k < keypoints[i].rows(); ++k) {
          std::mt19937 point_rng(static_cast<uint32_t>(point_of_keypoint[i][k]));  // the point's descriptor
          std::normal_distribution<float> point_normal(0, 1);
          Eigen::RowVectorXf d(32);
          for (int c = 0; c < 32; ++c) d[c] = point_normal(point_rng) + 0.05f * normal(rng);
          features.descriptors.row(k) = d.normalized();
        }
        descriptors.push_back(std::move(features));
      }
    }
    return {[this](image_t id) { return descriptors.at(id); }, &matcher};
  }
  std::vector<ImageFeatures> descriptors;

  // The truth with every camera moved and turned a little, and a focal length 3% off (what a
  // merge of chunk predictions leaves).
  Reconstruction Perturbed(double metres, double degrees, double k1 = 0, uint32_t seed = 3) const {
    std::mt19937 rng(seed);
    std::normal_distribution<double> normal(0, 1);
    Reconstruction reconstruction;
    reconstruction.components.push_back({0, {0}, truth.size()});
    for (size_t i = 0; i < truth.size(); ++i) {
      RegisteredImage image;
      image.image_id = static_cast<image_t>(i);
      image.camera = camera;
      image.camera.fx *= 1.03;
      image.camera.fy *= 1.03;
      image.camera.k1 = k1;
      image.camera.camera_id = static_cast<camera_t>(i);
      const Eigen::Vector3d axis = testing::Draw3(normal, rng);
      const Eigen::Quaterniond turn(Eigen::AngleAxisd(degrees * M_PI / 180, axis.normalized()));
      const Eigen::Vector3d center = truth[i].Inverse().translation + metres * testing::Draw3(normal, rng);
      const Eigen::Quaterniond rotation = (turn * truth[i].rotation).normalized();
      image.cam_from_world = Rigid3d(rotation, -(rotation * center));
      reconstruction.images.push_back(image);
    }
    return reconstruction;
  }

  // Perturbed (k1 known) with the listed images left out, as a merge that did not place them.
  Reconstruction PerturbedWithout(std::vector<image_t> left_out) const {
    Reconstruction reconstruction = Perturbed(0.1, 0.1, camera.k1);
    std::sort(left_out.rbegin(), left_out.rend());
    for (image_t id : left_out) reconstruction.images.erase(reconstruction.images.begin() + id);
    reconstruction.components[0].num_images = reconstruction.images.size();
    return reconstruction;
  }

  // Keeps `count` of pair (a, b)'s matches, each pairing a's keypoint with the keypoint of another
  // match: they reach triangulated points and agree with no pose.
  void Mismatch(image_t a, image_t b, size_t count) {
    auto& list = matches.at(PairKey(a, b));
    list.resize(count);
    std::vector<std::pair<uint32_t, uint32_t>> rotated = list;
    for (size_t m = 0; m < list.size(); ++m) rotated[m].second = list[(m + 17) % list.size()].second;
    list = rotated;
  }

  // GPS fixes of every image in the truth's frame (component 0's), `sigma` metres of noise per axis.
  PositionPriors NoisyGps(double sigma, uint32_t seed) const {
    std::mt19937 rng(seed);
    std::normal_distribution<double> noise(0, sigma);
    PositionPriors priors;
    priors.components = {0};
    for (image_t i = 0; i < truth.size(); ++i) {
      priors.positions[i] = truth[i].Inverse().translation + testing::Draw3(noise, rng);
    }
    return priors;
  }

  double Ate(const Reconstruction& reconstruction) const { return Trajectory(reconstruction).rmse; }
  TrajectoryError Trajectory(const Reconstruction& reconstruction) const {
    Points3d estimated(reconstruction.images.size(), 3), reference(reconstruction.images.size(), 3);
    for (size_t i = 0; i < reconstruction.images.size(); ++i) {
      estimated.row(static_cast<Eigen::Index>(i)) = reconstruction.images[i].ProjectionCenter().transpose();
      reference.row(static_cast<Eigen::Index>(i)) = truth[reconstruction.images[i].image_id].Inverse().translation.transpose();
    }
    return ComputeAte(estimated, reference);
  }
};

}  // namespace

TEST_CASE("global refinement brings perturbed poses and a wrong focal length back to the truth", "[refine]") {
  const Scene scene(0.5);
  // k1 known (distortion held): the focal length is well determined. Refining k1 from 0 too fits
  // the images as well but leaves focal length, k1 and flying height partly interchangeable over
  // a nadir block (the "doming" of aerial surveys), so it is checked by the fit and a smaller gain.
  const bool refine_k1 = GENERATE(false, true);
  Reconstruction reconstruction = scene.Perturbed(0.3, 0.3, refine_k1 ? 0.0 : scene.camera.k1);
  const double before = scene.Ate(reconstruction);
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = refine_k1;
  const RefineSummary summary =
      RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
  for (const RefineRound& round : summary.rounds) {
    UNSCOPED_INFO("round: " << round.initial_rmse_px << " -> " << round.final_rmse_px << " px, " << round.iterations
                            << " iterations, " << round.points << " points, " << round.filtered_observations
                            << " observations filtered");
  }
  REQUIRE(summary.applied);
  CHECK(summary.cameras == 1);  // one physical camera: one size, no priors
  CHECK(summary.tracks.inconsistent_tracks == 0);
  CHECK(summary.rounds.size() == 2);
  CHECK(summary.rounds.front().initial_rmse_px > 1.0);
  // The noise is 0.5 px per coordinate, what a refined model's RMSE per coordinate comes to.
  CHECK(summary.final_rmse_px < 0.55);
  CHECK(summary.mean_error_px < 0.8);
  CHECK(summary.points > 2400);
  CHECK(reconstruction.sparse_points.size() == summary.points);
  const double after = scene.Ate(reconstruction);
  INFO("ATE before " << before << " m, after " << after << " m, k1 refined: " << refine_k1);
  CHECK(before > 0.3);
  CHECK(after < (refine_k1 ? before / 3 : 0.03));
  for (const RegisteredImage& image : reconstruction.images) {
    CHECK(image.camera.camera_id == 0);  // shared intrinsics
    if (!refine_k1) CHECK(image.camera.fx == Approx(scene.camera.fx).epsilon(0.005));
  }
  // Every observation of every point names a real keypoint and its pixel.
  for (const SparsePoint& point : reconstruction.sparse_points) {
    REQUIRE(point.track.size() >= 2);
    for (const PointObservation& observation : point.track) {
      REQUIRE(observation.keypoint < scene.keypoints[observation.image_id].rows());
      CHECK(observation.pixel == scene.keypoints[observation.image_id].row(observation.keypoint).transpose());
    }
  }
  reconstruction.Check();
}

TEST_CASE("global refinement: track selection adjusts fewer tracks and refines the other points alone",
          "[refine]") {
  const Scene scene(0.5);
  // every track / selection in round 1, then a polishing round of every track (the default) /
  // selection in both rounds / selection in round 1, then a polishing round that selects too
  // (2: polish_selection_min_observations, as on the largest problems)
  const std::vector<int> selection_rounds = {0, 1, -1, 2};
  std::map<int, Reconstruction> refined;
  std::map<int, RefineSummary> summaries;
  for (const int rounds : selection_rounds) {
    refined[rounds] = scene.Perturbed(0.3, 0.3, scene.camera.k1);
    RefineOptions options;
    options.num_threads = 2;
    options.refine_distortion = false;
    options.track_selection_cell_px = rounds == 0 ? 0 : 100;  // 8 x 6 cells over the 800 x 600 images
    options.track_selection_min_per_image = 60;
    options.track_selection_min_observations = 0;  // the scene's 30,000 are below the default
    options.track_selection_rounds = rounds == 2 ? 1 : rounds;
    options.polish_selection_min_observations = rounds == 2 ? 1 : 0;
    // This block's polishing round converges in 7 - 9 iterations; the default 5 (enough on
    // odm_seneca, tiny and large) stops it at 0.020 m.
    options.polish_iterations = 10;
    summaries[rounds] = RefineReconstruction(&refined[rounds], scene.images, scene.matches, scene.Source(), options);
    REQUIRE(summaries[rounds].applied);
    REQUIRE(summaries[rounds].rounds.size() == 2);
  }
  const RefineSummary& all = summaries[0];
  for (const int rounds : {1, -1, 2}) {
    for (size_t r = 0; r < 2; ++r) {
      const RefineRound& a = all.rounds[r];
      const RefineRound& s = summaries[rounds].rounds[r];
      CAPTURE(rounds, r, a.points, a.observations, a.iterations, s.points, s.observations, s.points_refined_alone,
              s.iterations);
      CHECK(a.points_refined_alone == 0);
      if (r == 0 || rounds != 1) {
        // Every image keeps at least 60 selected tracks (it sees about 1,000 points); the long
        // tracks go first, so far fewer are adjusted than there are.
        CHECK(s.observations >= 60 * scene.truth.size());
        CHECK(s.points < a.points / 3);
        CHECK(s.points_refined_alone > 0);
        // Round 1 starts from the same triangulation; round 2 from what each first round kept.
        if (r == 0) CHECK(s.points + s.points_refined_alone == a.points);
        CHECK(static_cast<double>(s.points + s.points_refined_alone) == Approx(a.points).epsilon(0.02));
        if (rounds == 2 && r == 1) CHECK(s.iterations <= 10 + 1);  // selecting, but capped as a polish
      } else {
        // The polishing round adjusts every track, with at most polish_iterations iterations.
        CHECK(s.points_refined_alone == 0);
        CHECK(static_cast<double>(s.points) == Approx(a.points).epsilon(0.02));
        CHECK(s.iterations <= 10 + 1);
      }
    }
  }
  const double ate_all = scene.Ate(refined[0]), ate_polished = scene.Ate(refined[1]), ate_selected = scene.Ate(refined[-1]);
  INFO("ATE every track " << ate_all << " m, selected then polished " << ate_polished << " m, selected in both rounds "
                          << ate_selected << " m");
  CHECK(ate_all < 0.03);
  // Selected then polished: the model of every track. Selected throughout: the points refined
  // alone fit (the same final error), but fewer tracks hold the cameras, a worse ATE here.
  CHECK(ate_polished < 1.2 * ate_all + 0.002);
  CHECK(refined[1].images[0].camera.fx == Approx(scene.camera.fx).epsilon(0.005));
  CHECK(summaries[1].mean_error_px == Approx(all.mean_error_px).epsilon(0.02));
  CHECK(ate_selected < 0.15);
  CHECK(summaries[-1].mean_error_px == Approx(all.mean_error_px).epsilon(0.1));
  CHECK(scene.Ate(refined[2]) < 0.15);
  CHECK(summaries[2].mean_error_px == Approx(all.mean_error_px).epsilon(0.1));
  for (const int rounds : selection_rounds) CHECK(summaries[rounds].points >= all.points * 99 / 100);
  RefineOptions bad;
  bad.track_selection_cell_px = -1;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine.track_selection_cell_px"));
  bad = RefineOptions();
  bad.track_selection_rounds = -2;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine.track_selection_rounds"));
  bad = RefineOptions();
  bad.track_selection_min_observations = -1;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine.track_selection_min_observations"));
  bad = RefineOptions();
  bad.polish_selection_min_observations = -1;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine.polish_selection_min_observations"));
  bad = RefineOptions();
  bad.polish_iterations = -1;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine.polish_iterations"));
}

TEST_CASE("global refinement: polish_intrinsics false holds the intrinsics where the selecting round left them",
          "[refine]") {
  const Scene scene(0.5);
  // rounds = 1: the selecting round alone; 2 with the intrinsics held, then refined, in round 2.
  const auto run = [&](int rounds, bool polish_intrinsics, Reconstruction* refined) {
    *refined = scene.Perturbed(0.3, 0.3, scene.camera.k1);  // the focal length 3% off
    RefineOptions options;
    options.num_threads = 1;  // one thread: the two first rounds are the same computation, bit for bit
    options.rounds = rounds;
    options.guided_matching = false;
    options.refine_distortion = false;  // k1 known: the focal length is the intrinsic to find
    options.track_selection_min_per_image = 60;
    options.track_selection_min_observations = 0;
    options.polish_iterations = 10;
    options.polish_intrinsics = polish_intrinsics;
    options.register_leftovers = false;  // no leftovers' round after the rounds
    const RefineSummary summary = RefineReconstruction(refined, scene.images, scene.matches, scene.Source(), options);
    REQUIRE(summary.applied);
    REQUIRE(summary.rounds.size() == static_cast<size_t>(rounds));
    return summary;
  };
  Reconstruction selected, held, polished;
  run(1, true, &selected);
  const RefineSummary held_summary = run(2, false, &held);
  run(2, true, &polished);
  const Camera &after_selection = selected.images[0].camera, &after_held = held.images[0].camera,
               &after_polish = polished.images[0].camera;
  CAPTURE(after_selection.fx, after_held.fx, after_polish.fx);
  // Round 2 held the focal length exactly where round 1 left it, or refined it.
  CHECK(after_held.fx == after_selection.fx);
  CHECK(after_polish.fx != after_selection.fx);
  // The poses and points were still polished.
  CHECK(held_summary.rounds[1].iterations >= 2);
  CHECK(held_summary.rounds[1].final_rmse_px <= held_summary.rounds[1].initial_rmse_px);
  // Here (no GPS, 60 selected tracks per image) round 1 leaves the focal length 1.5% off, and
  // only the polish that refines it finds it: holding the intrinsics suits a selection that
  // already determines them (`large`'s 1 M observations with GPS), not this one.
  const double ate_held = scene.Ate(held), ate_polished = scene.Ate(polished);
  INFO("ATE intrinsics held in round 2 " << ate_held << " m, refined " << ate_polished << " m");
  CHECK(std::abs(after_polish.fx - scene.camera.fx) < 0.5 * std::abs(after_selection.fx - scene.camera.fx));
  CHECK(ate_polished < 0.03);
  CHECK(ate_held > ate_polished);
  CHECK(ate_held < 0.2);
}

TEST_CASE("global refinement: refine_k2 fits a lens with k2 (COLMAP's RADIAL) and without it k2 is held", "[refine]") {
  // k2 = 0.02 moves a corner pixel by about 6 px. The model starts from k1 = k2 = 0 with the
  // focal length known and held: over a nadir block, focal length, k1, k2 and the flying height
  // are otherwise partly interchangeable (the test above), and this checks the k2 term itself.
  const Scene scene(0.3, 7, 0.02);
  const auto refine = [&](bool refine_k2, Reconstruction* reconstruction) {
    *reconstruction = scene.Perturbed(0.3, 0.3);
    for (RegisteredImage& image : reconstruction->images) {
      image.camera.fx = scene.camera.fx;
      image.camera.fy = scene.camera.fy;
      image.camera.k2 = 0;
    }
    RefineOptions options;
    options.num_threads = 2;
    options.refine_focal = false;
    options.refine_k2 = refine_k2;
    const RefineSummary summary =
        RefineReconstruction(reconstruction, scene.images, scene.matches, scene.Source(), options);
    REQUIRE(summary.applied);
    return summary;
  };
  Reconstruction radial, simple_radial;
  const RefineSummary with_k2 = refine(true, &radial), without_k2 = refine(false, &simple_radial);
  const Camera& fitted = radial.images.front().camera;
  INFO("k1 " << fitted.k1 << ", k2 " << fitted.k2 << "; RMSE " << with_k2.final_rmse_px << " px with k2, "
             << without_k2.final_rmse_px << " px without; ATE " << scene.Ate(radial) << " m with k2, "
             << scene.Ate(simple_radial) << " m without");
  CHECK(fitted.k2 == Approx(0.02).margin(0.003));
  CHECK(fitted.k1 == Approx(scene.camera.k1).margin(0.003));
  CHECK(with_k2.final_rmse_px < 0.35);                             // the 0.3 px noise
  CHECK(without_k2.final_rmse_px > with_k2.final_rmse_px + 0.01);  // k1 alone takes up most of k2, not all
  CHECK(scene.Ate(radial) < 0.03);
  CHECK(scene.Ate(radial) < scene.Ate(simple_radial) / 2);
  for (const RegisteredImage& image : simple_radial.images) CHECK(image.camera.k2 == 0.0);  // held
  for (const RegisteredImage& image : radial.images) CHECK(image.camera.k2 == fitted.k2);   // shared
}

TEST_CASE("global refinement: robust rounds first, then the squared loss over what they kept", "[refine]") {
  // Noise of 2 px per coordinate, twice the Cauchy scale: the Cauchy loss discounts good
  // observations too (a 2 px residual weighs a fifth of what it does in least squares), so the
  // last round's squared loss, the maximum-likelihood fit of what the robust round kept, lands
  // nearer the truth on average (not in every draw: 4 of these 6). A pair's matches paired
  // crosswise must not get into the squared round.
  // squared_loss_max_outlier_share = 0: robust_rounds alone decides (this noise is Gaussian, so
  // the residuals' tail would turn the second round squared by itself; the next test).
  const auto refine = [](const Scene& scene, int robust_rounds, RefineSummary* summary) {
    Reconstruction reconstruction = scene.Perturbed(0.2, 0.2, scene.camera.k1);
    RefineOptions options;
    options.num_threads = 2;
    options.refine_distortion = false;
    options.robust_rounds = robust_rounds;
    options.squared_loss_max_outlier_share = 0;
    *summary = RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
    REQUIRE(summary->applied);
    return scene.Ate(reconstruction);
  };
  double sum_squared_last = 0, sum_robust_only = 0;
  for (uint32_t seed = 1; seed <= 6; ++seed) {
    Scene scene(2.0, seed);
    scene.Mismatch(0, 1, 30);
    RefineSummary squared_last, robust_only;
    const double a = refine(scene, 1, &squared_last), b = refine(scene, RefineOptions().robust_rounds, &robust_only);
    UNSCOPED_INFO("seed " << seed << ": ATE robust then squared " << a << " m, robust only " << b << " m");
    REQUIRE(squared_last.rounds.size() == 2);
    CHECK(squared_last.rounds[0].robust);
    CHECK_FALSE(squared_last.rounds[1].robust);
    CHECK(robust_only.rounds[0].robust);  // robust_rounds' default: every round robust
    CHECK(robust_only.rounds[1].robust);
    CHECK(robust_only.rounds[0].outlier_share == -1.0);  // not measured
    CHECK(squared_last.final_rmse_px < 2.0);  // per coordinate: the noise, cut at 4 px; no wrong match left
    sum_squared_last += a;
    sum_robust_only += b;
    if (seed == 1) {
      RefineSummary squared_only;
      refine(scene, 0, &squared_only);
      CHECK_FALSE(squared_only.rounds[0].robust);
    }
  }
  CHECK(sum_squared_last < 0.9 * sum_robust_only);
}

TEST_CASE("global refinement: the residuals' tail picks the later rounds' loss", "[refine]") {
  // Gaussian keypoint noise leaves no observation beyond 10 times the median error after the
  // robust first round: the second round is squared. With 5% of the keypoints 2-3.5 px off (a
  // tail within the 4 px filter, beyond 10 times the 0.12 px median) it stays robust, and does
  // better there than a squared second round (robust_rounds = 1).
  const auto refine = [](const Scene& scene, const RefineOptions& options, RefineSummary* summary) {
    Reconstruction reconstruction = scene.Perturbed(0.2, 0.2, scene.camera.k1);
    *summary = RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
    REQUIRE(summary->applied);
    REQUIRE(summary->rounds.size() == 2);
    return scene.Ate(reconstruction);
  };
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = false;
  REQUIRE(options.squared_loss_max_outlier_share == 0.008);
  REQUIRE(options.robust_rounds == -1);
  RefineOptions squared_second = options;
  squared_second.robust_rounds = 1;
  double tailed_default = 0, tailed_squared = 0;
  for (uint32_t seed = 1; seed <= 3; ++seed) {
    Scene scene(0.1, seed);
    RefineSummary gaussian;
    const double gaussian_ate = refine(scene, options, &gaussian);
    CAPTURE(seed, gaussian.rounds[0].outlier_share, gaussian_ate);
    CHECK(gaussian.rounds[0].robust);
    CHECK(gaussian.rounds[0].outlier_share >= 0.0);
    CHECK(gaussian.rounds[0].outlier_share <= options.squared_loss_max_outlier_share);
    CHECK_FALSE(gaussian.rounds[1].robust);
    CHECK(gaussian.rounds[1].outlier_share == -1.0);  // a squared round is not measured
    CHECK(gaussian_ate < 0.01);

    std::mt19937 rng(100 + seed);
    std::uniform_real_distribution<double> unit(0, 1);
    for (Keypoints& keypoints : scene.keypoints) {
      for (Eigen::Index k = 0; k < keypoints.rows(); ++k) {
        if (unit(rng) >= 0.05) continue;
        const double angle = 2 * M_PI * unit(rng), length = 2.0 + 1.5 * unit(rng);
        keypoints(k, 0) += static_cast<float>(length * std::cos(angle));
        keypoints(k, 1) += static_cast<float>(length * std::sin(angle));
      }
    }
    RefineSummary tailed, forced;
    const double a = refine(scene, options, &tailed), b = refine(scene, squared_second, &forced);
    CAPTURE(tailed.rounds[0].outlier_share, a, b);
    CHECK(tailed.rounds[0].outlier_share > 0.02);
    CHECK(tailed.rounds[1].robust);
    CHECK(tailed.rounds[1].outlier_share > 0.02);
    CHECK_FALSE(forced.rounds[1].robust);
    tailed_default += a;
    tailed_squared += b;
  }
  UNSCOPED_INFO("ATE with the tail, summed over 3 scenes: robust " << tailed_default << " m, squared second round "
                                                                    << tailed_squared << " m");
  CHECK(tailed_default < tailed_squared);
  // Off: every round robust (robust_rounds' default); a share outside [0, 1] is refused.
  options.squared_loss_max_outlier_share = 0;
  Scene scene(0.1, 1);
  RefineSummary off;
  refine(scene, options, &off);
  CHECK(off.rounds[1].robust);
  options.squared_loss_max_outlier_share = 1.5;
  CHECK_THROWS_WITH(options.Check(), Catch::Contains("squared_loss_max_outlier_share must be in [0, 1]"));
}

TEST_CASE("global refinement carries the backbone's dense points with the cameras they came from", "[refine]") {
  const Scene scene(0.5);
  Reconstruction reconstruction = scene.Perturbed(0.3, 0.3, scene.camera.k1);
  // The Sim(3) that aligns a model's cameras with the truth.
  const auto to_truth = [&](const Reconstruction& model) {
    Points3d estimated(model.images.size(), 3), reference(model.images.size(), 3);
    for (size_t i = 0; i < model.images.size(); ++i) {
      estimated.row(static_cast<Eigen::Index>(i)) = model.images[i].ProjectionCenter().transpose();
      reference.row(static_cast<Eigen::Index>(i)) = scene.truth[model.images[i].image_id].Inverse().translation.transpose();
    }
    return ComputeAte(estimated, reference).reference_from_estimate;
  };
  // Each image's dense points are every 10th ground point it sees, at its true depth (in the
  // perturbed model's units) along its pixel's ray through the perturbed camera (focal length 3%
  // off): what a backbone predicts, a depth per pixel of its own camera, so they are as wrong as
  // that camera's pose and intrinsics.
  const double units = to_truth(reconstruction).scale;
  std::vector<Eigen::Vector3d> dense, truth;
  std::vector<image_t> source;
  for (const RegisteredImage& image : reconstruction.images) {
    for (size_t k = 0; k < scene.point_of_keypoint[image.image_id].size(); k += 10) {
      const Eigen::Vector3d& point = scene.points[scene.point_of_keypoint[image.image_id][k]];
      const Eigen::Vector3d in_camera = scene.truth[image.image_id] * point;
      const Eigen::Vector2d ray = image.camera.CamFromImg(scene.camera.ImgFromCam(in_camera));
      dense.push_back(image.cam_from_world.Inverse() * (in_camera.z() * ray.homogeneous() / units));
      truth.push_back(point);
      source.push_back(image.image_id);
    }
  }
  const Eigen::Index n = static_cast<Eigen::Index>(dense.size());
  reconstruction.points.resize(n, 3);
  for (Eigen::Index k = 0; k < n; ++k) reconstruction.points.row(k) = dense[k].cast<float>().transpose();
  reconstruction.colors = Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor>::Zero(n, 3);
  reconstruction.point_confidence = Eigen::VectorXf::Ones(n);
  reconstruction.point_image = source;
  reconstruction.point_component.assign(dense.size(), 0);
  // Mean distance to the truth after the Sim(3) that aligns the cameras with it.
  const auto error = [&](const Reconstruction& model) {
    const Sim3d alignment = to_truth(model);
    double sum = 0;
    for (Eigen::Index k = 0; k < n; ++k) {
      sum += (alignment * model.points.row(k).transpose().cast<double>() - truth[static_cast<size_t>(k)]).norm();
    }
    return sum / static_cast<double>(n);
  };
  const double before = error(reconstruction);
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = false;
  Reconstruction unrefined = reconstruction;
  const RefineSummary summary = RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(summary.applied);
  CHECK(summary.dense_points_moved == static_cast<size_t>(n));
  const double after = error(reconstruction);
  INFO("dense points " << before << " m from the ground before the refinement, " << after << " m after; camera ATE "
                       << scene.Ate(reconstruction) << " m");
  CHECK(before > 0.3);
  CHECK(after < 0.05);
  CHECK(reconstruction.point_image == source);
  reconstruction.Check();
  // Off: the dense points stay as the merge left them.
  options.mode = RefineMode::kNone;
  const RefineSummary none = RefineReconstruction(&unrefined, scene.images, scene.matches, scene.Source(), options);
  CHECK(none.dense_points_moved == 0);
  CHECK(error(unrefined) == Approx(before));
}

TEST_CASE("global refinement: GPS priors on the centres fix the gauge, collinear or unlisted ones do not", "[refine]") {
  const Scene scene(0.3);
  // The merged model 8 m and 2 degrees off the GPS frame (a georeferencing error), and GPS
  // positions 1 m off the true centres.
  const Rigid3d gauge_error(Eigen::Quaterniond(Eigen::AngleAxisd(2 * M_PI / 180, Eigen::Vector3d::UnitZ())),
                            Eigen::Vector3d(6, -4, 4));
  Reconstruction reconstruction = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  for (RegisteredImage& image : reconstruction.images) image.cam_from_world = image.cam_from_world * gauge_error.Inverse();
  const PositionPriors priors = scene.NoisyGps(1.0, 11);
  const auto absolute_error = [&](const Reconstruction& model) {  // no alignment
    double sum = 0;
    for (const RegisteredImage& image : model.images) {
      sum += (image.ProjectionCenter() - scene.truth[image.image_id].Inverse().translation).squaredNorm();
    }
    return std::sqrt(sum / static_cast<double>(model.images.size()));
  };
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = false;
  Reconstruction with_priors = reconstruction;
  const double before = absolute_error(with_priors);
  const RefineSummary summary =
      RefineReconstruction(&with_priors, scene.images, scene.matches, scene.Source(), options, priors);
  REQUIRE(summary.applied);
  CHECK(summary.prior_components == std::vector<uint32_t>{0});
  CHECK(summary.rounds.front().priors == scene.truth.size());
  // Moved onto the GPS by a robust similarity before the first round: near the noise already.
  CHECK(summary.rounds.front().initial_prior_rmse_m < 2.0);
  CHECK(summary.rounds.back().final_prior_rmse_m < 2.0);  // the GPS noise, about sqrt(3) m
  CHECK(summary.final_rmse_px < 0.4);                    // the priors do not bend the model
  const double after = absolute_error(with_priors);
  INFO("centres " << before << " m from the truth before, " << after << " m after");
  CHECK(before > 7.0);
  // 24 GPS fixes of 1 m noise over a 40 x 30 m block hold position, heading and scale to well
  // under a metre (the centres' mean error from the GPS noise alone is about 0.35 m).
  CHECK(after < 1.0);
  CHECK(scene.Ate(with_priors) < 0.03);  // and the shape is the vision's

  // Unlisted component, priors off, or all on one line: the gauge stays where it was.
  for (int variant = 0; variant < 3; ++variant) {
    Reconstruction model = reconstruction;
    PositionPriors other = priors;
    RefineOptions other_options = options;
    if (variant == 0) other.components.clear();
    if (variant == 1) other_options.position_prior = false;
    if (variant == 2) {
      for (auto& [id, position] : other.positions) position.y() = 0.01 * position.x();
    }
    const RefineSummary held =
        RefineReconstruction(&model, scene.images, scene.matches, scene.Source(), other_options, other);
    REQUIRE(held.applied);
    CHECK(held.prior_components.empty());
    CHECK(held.rounds.front().priors == 0);
    CHECK(absolute_error(model) > 7.0);
  }
  RefineOptions bad;
  bad.prior_sigma_vertical_m = 0;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("prior_sigma"));
}

TEST_CASE("global refinement places images no chunk registered and says why others stay out", "[refine]") {
  Scene scene(0.3);
  // Image 7 was not registered by any chunk; image 20 has no verified match at all.
  for (image_t other = 0; other < scene.truth.size(); ++other) {
    if (other != 20) scene.matches.erase(PairKey(20, other));
  }
  Reconstruction reconstruction = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  reconstruction.images.erase(reconstruction.images.begin() + 20);
  reconstruction.images.erase(reconstruction.images.begin() + 7);
  reconstruction.components[0].num_images = reconstruction.images.size();
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = false;
  const RefineSummary summary =
      RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(summary.applied);
  CHECK(summary.registered_images == std::vector<image_t>{7});
  REQUIRE(summary.unplaced.size() == 1);
  CHECK(summary.unplaced[0].first == 20);
  CHECK(summary.unplaced[0].second == "no verified match with a registered image");
  CHECK(summary.rounds.size() == 3);  // two, and one more with the placed image
  REQUIRE(reconstruction.images.size() == 23);
  CHECK(reconstruction.components[0].num_images == 23);
  const RegisteredImage* placed = reconstruction.FindImage(7);
  REQUIRE(placed != nullptr);
  CHECK(placed->source_chunk == kInvalidChunkId);
  CHECK(placed->camera.camera_id == reconstruction.images[0].camera.camera_id);
  CHECK(scene.Ate(reconstruction) < 0.03);  // image 7 included
  size_t observations = 0;
  for (const SparsePoint& point : reconstruction.sparse_points) {
    for (const PointObservation& observation : point.track) observations += observation.image_id == 7 ? 1 : 0;
  }
  CHECK(observations > 200);
  reconstruction.Check();

  // Without the option the image stays out and is not reported as placed.
  Reconstruction again = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  again.images.erase(again.images.begin() + 7);
  options.register_leftovers = false;
  const RefineSummary off = RefineReconstruction(&again, scene.images, scene.matches, scene.Source(), options);
  CHECK(off.registered_images.empty());
  CHECK(again.FindImage(7) == nullptr);
}

TEST_CASE("global refinement drops non-finite keypoints and wrong matches, and reports them", "[refine]") {
  Scene scene(0.3);
  // NaN keypoints in image 5 and a wrong match chain (image 0's keypoint 0 matched to a random
  // keypoint of image 1, and image 1's to another of image 2).
  scene.keypoints[5].row(0).setConstant(std::numeric_limits<float>::quiet_NaN());
  scene.keypoints[5].row(1).setConstant(std::numeric_limits<float>::infinity());
  scene.matches[PairKey(0, 1)].emplace_back(0, 17);
  Reconstruction reconstruction = scene.Perturbed(0.1, 0.1);
  RefineOptions options;
  options.num_threads = 2;
  const RefineSummary summary =
      RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(summary.applied);
  CHECK(summary.nonfinite_observations >= 2);
  // Keypoint 0 of image 0 would join two tracks: the conflicting match is left out of them.
  CHECK(summary.tracks.conflicting_matches >= 1);
  CHECK(summary.tracks.inconsistent_tracks == 0);
  CHECK(summary.final_rmse_px < 0.6);
  for (const SparsePoint& point : reconstruction.sparse_points) {
    for (const PointObservation& observation : point.track) REQUIRE(observation.pixel.allFinite());
  }
}

TEST_CASE("global refinement: an image whose merged pose or camera is not finite is placed again or reported",
          "[refine]") {
  const Scene scene(0.3);
  RefineOptions options;
  options.num_threads = 2;
  const bool bad_camera = GENERATE(false, true);
  Reconstruction reconstruction = scene.Perturbed(0.1, 0.1);
  if (bad_camera) {
    reconstruction.images[6].camera.fx = std::numeric_limits<double>::quiet_NaN();
  } else {
    reconstruction.images[6].cam_from_world.translation.x() = std::numeric_limits<double>::quiet_NaN();
  }
  const Reconstruction merged = reconstruction;
  const RefineSummary summary = RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
  INFO("message: " << summary.message << "; bad camera: " << bad_camera);
  REQUIRE(summary.applied);
  CHECK_THAT(summary.message, Catch::Contains("image 6: its merged pose or camera is not finite"));
  // Placed again by PnP on the refined model, with finite intrinsics, near the truth.
  CHECK(summary.registered_images == std::vector<image_t>{6});
  CHECK(summary.unplaced.empty());
  const RegisteredImage* six = reconstruction.FindImage(6);
  REQUIRE(six != nullptr);
  CHECK(std::isfinite(six->camera.fx));
  CHECK(scene.Ate(reconstruction) < 0.1);  // merged 0.1 m / 0.1 deg off; k1 refined from 0 (see the first case)
  CHECK(reconstruction.components.at(0).num_images == merged.images.size());
  reconstruction.Check();

  // Without the leftover registration it stays out and is reported; the rest is refined.
  Reconstruction again = merged;
  options.register_leftovers = false;
  const RefineSummary out = RefineReconstruction(&again, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(out.applied);
  REQUIRE(out.unplaced.size() == 1);
  CHECK(out.unplaced[0].first == 6);
  CHECK_THAT(out.unplaced[0].second, Catch::Contains("not finite"));
  CHECK(again.FindImage(6) == nullptr);
  CHECK(again.images.size() == merged.images.size() - 1);
  CHECK(again.components.at(0).num_images == merged.images.size() - 1);
  again.Check();
}

TEST_CASE("global refinement: an unreadable image is left out and named, bad indices throw", "[refine]") {
  const Scene scene(0.3);
  RefineOptions options;
  options.num_threads = 2;
  Reconstruction reconstruction = scene.Perturbed(0.05, 0.05);
  const KeypointSource failing = [&](image_t id) -> Keypoints {
    if (id == 4) throw std::runtime_error("features of 4.jpg are damaged");
    return scene.keypoints.at(id);
  };
  const RefineSummary summary = RefineReconstruction(&reconstruction, scene.images, scene.matches, failing, options);
  CHECK(summary.applied);
  CHECK_THAT(summary.message, Catch::Contains("features of 4.jpg are damaged"));
  for (const SparsePoint& point : reconstruction.sparse_points) {
    for (const PointObservation& observation : point.track) REQUIRE(observation.image_id != 4);
  }

  const KeypointSource truncated = [&](image_t id) -> Keypoints { return scene.keypoints.at(id).topRows(3); };
  Reconstruction other = scene.Perturbed(0.05, 0.05);
  CHECK_THROWS_WITH(RefineReconstruction(&other, scene.images, scene.matches, truncated, options),
                    Catch::Contains("keypoints, a match names keypoint"));
}

TEST_CASE("global refinement off leaves the model as it is, bad options are refused", "[refine]") {
  const Scene scene(0.3);
  Reconstruction reconstruction = scene.Perturbed(0.2, 0.2);
  const Reconstruction before = reconstruction;
  RefineOptions options;
  options.mode = RefineMode::kNone;
  const RefineSummary summary =
      RefineReconstruction(&reconstruction, scene.images, scene.matches, scene.Source(), options);
  CHECK_FALSE(summary.applied);
  CHECK(reconstruction.sparse_points.empty());
  for (size_t i = 0; i < before.images.size(); ++i) {
    CHECK(reconstruction.images[i].cam_from_world.translation == before.images[i].cam_from_world.translation);
  }
  CHECK(RefineModeFromName("ba") == RefineMode::kBundleAdjustment);
  CHECK(std::string(RefineModeName(RefineMode::kNone)) == "none");
  CHECK_THROWS_WITH(RefineModeFromName("lm"), Catch::Contains("unknown refinement 'lm'"));
  RefineOptions bad;
  bad.rounds = 0;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine.rounds"));
  bad = RefineOptions();
  bad.triangulation.min_angle_deg = -1;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("min_angle_deg"));
  bad = RefineOptions();
  bad.robust_rounds = -2;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine.robust_rounds must be >= -1"));
  bad = RefineOptions();
  bad.refine_distortion = false;
  bad.refine_k2 = true;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("refine_k2 needs refine_distortion"));
}

namespace {
// The leftover tests' refinement: k1 held, no pose-guided matching.
RefineOptions LeftoverOptions() {
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = false;
  options.guided_matching = false;
  return options;
}
}  // namespace

TEST_CASE("global refinement: an image whose own tracks mostly disagree with its pose is placed again", "[refine]") {
  // Image 9's merged pose is 4 m and 3 degrees off, and one iteration of one round cannot bring it
  // back: its observations end beyond the 4 px filter. min_image_observations = 0 leaves the
  // few-points rule out, so it is the share of agreeing observations that sends it to PnP.
  Scene scene(0.3);
  const auto refine = [&](double ratio, Reconstruction* reconstruction) {
    *reconstruction = scene.Perturbed(0.05, 0.05, scene.camera.k1);
    RegisteredImage& wrong = reconstruction->images[9];
    const Eigen::Quaterniond turn(Eigen::AngleAxisd(3.0 * M_PI / 180, Eigen::Vector3d(1, 1, 0).normalized()));
    const Eigen::Vector3d centre = wrong.cam_from_world.Inverse().translation + Eigen::Vector3d(4.0, 0, 0);
    const Eigen::Quaterniond rotation = (turn * wrong.cam_from_world.rotation).normalized();
    wrong.cam_from_world = Rigid3d(rotation, -(rotation * centre));
    RefineOptions options = LeftoverOptions();
    options.rounds = 1;
    options.max_iterations = 1;
    options.min_image_observations = 0;
    options.min_image_inlier_ratio = ratio;
    return RefineReconstruction(reconstruction, scene.images, scene.matches, scene.Source(), options);
  };
  const auto centre_error = [&](const Reconstruction& reconstruction) {
    return (reconstruction.FindImage(9)->cam_from_world.Inverse().translation - scene.truth[9].Inverse().translation)
        .norm();
  };
  Reconstruction checked, unchecked;
  const RefineSummary on = refine(0.5, &checked), off = refine(0.0, &unchecked);
  REQUIRE(on.applied);
  REQUIRE(off.applied);
  INFO("image 9 " << centre_error(checked) << " m off with the check, " << centre_error(unchecked) << " m without");
  CHECK(on.replaced_images == std::vector<image_t>{9});
  CHECK(on.rounds.size() == 2);  // and one more round with the image placed again
  CHECK(centre_error(checked) < 0.1);
  CHECK(off.replaced_images.empty());
  CHECK(centre_error(unchecked) > 2.0);
  CHECK(on.weak_images.empty());
  checked.Check();
  RefineOptions bad;
  bad.min_image_inlier_ratio = 1.5;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("min_image_inlier_ratio must be in [0, 1]"));
}

TEST_CASE("global refinement places leftovers the graph left without verified matches by matching near images",
          "[refine]") {
  Scene scene(0.3);
  // Image 20 has no verified match; image 9 keeps ten (its pairs rejected by the graph but one).
  for (image_t other = 0; other < scene.truth.size(); ++other) {
    if (other != 20) scene.matches.erase(PairKey(20, other));
    if (other != 9 && other != 10) scene.matches.erase(PairKey(9, other));
  }
  scene.matches.at(PairKey(9, 10)).resize(10);
  const auto merged = [&] { return scene.PerturbedWithout({9, 20}); };
  const SiftMatcher matcher;
  const FeatureAccess features = scene.Features(matcher);
  RefineOptions options = LeftoverOptions();
  // Without the features they stay out, with the reason.
  Reconstruction plain = merged();
  const RefineSummary without = RefineReconstruction(&plain, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(without.unplaced.size() == 2);
  CHECK(without.unplaced[0].second == "10 of its verified matches reach triangulated points, 30 needed");
  CHECK(without.unplaced[1].second == "no verified match with a registered image");
  CHECK(without.leftover_spatial_pairs == 0);

  // No GPS: matched with the ten images nearest in capture order, and placed where they are.
  Reconstruction spatial = merged();
  const RefineSummary with =
      RefineReconstruction(&spatial, scene.images, scene.matches, scene.Source(), options, {}, features);
  REQUIRE(with.applied);
  CHECK(with.registered_images == std::vector<image_t>{9, 20});
  CHECK(with.unplaced.empty());
  CHECK(with.leftover_spatial_pairs == 20);
  REQUIRE(spatial.images.size() == 24);
  CHECK(scene.Ate(spatial) < 0.03);
  for (image_t id : {9u, 20u}) {
    const RegisteredImage* image = spatial.FindImage(id);
    REQUIRE(image != nullptr);
    // 0.08-0.10 m (image 9 holds 10 verified matches and those of matching by descriptors alone).
    CHECK((image->ProjectionCenter() - scene.truth[id].Inverse().translation).norm() < 0.12);
  }
  spatial.Check();

  // With GPS the partners are the nearest by it (three each here).
  PositionPriors gps;
  for (image_t id = 0; id < scene.truth.size(); ++id) gps.positions[id] = scene.truth[id].Inverse().translation;
  options.leftover_partners = 3;
  Reconstruction near = merged();
  const RefineSummary by_gps =
      RefineReconstruction(&near, scene.images, scene.matches, scene.Source(), options, gps, features);
  CHECK(by_gps.registered_images == std::vector<image_t>{9, 20});
  CHECK(by_gps.leftover_spatial_pairs == 6);
  // An image whose features cannot be read stays out and says so.
  const FeatureAccess failing{[&](image_t id) {
                                if (id == 20) throw std::runtime_error("20.jpg: damaged");
                                return features.features(id);
                              },
                              &matcher};
  Reconstruction damaged = merged();
  const RefineSummary unreadable =
      RefineReconstruction(&damaged, scene.images, scene.matches, scene.Source(), options, {}, failing);
  CHECK(unreadable.registered_images == std::vector<image_t>{9});
  REQUIRE(unreadable.unplaced.size() == 1);
  CHECK_THAT(unreadable.unplaced[0].second, Catch::Contains("its features cannot be read (20.jpg: damaged)"));

  RefineOptions bad;
  bad.leftover_partners = -1;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("leftover_partners"));
}

TEST_CASE("global refinement: a leftover PnP placed gains the observations pose-guided matching finds for it",
          "[refine]") {
  Scene scene(0.3);
  // Image 9 keeps one verified pair, with 10, and 40 of its matches: enough for PnP (30), so the
  // near images are not matched for it, and it is placed from those 40.
  for (image_t other = 0; other < scene.truth.size(); ++other) {
    if (other != 10) scene.matches.erase(PairKey(9, other));
  }
  scene.matches.at(PairKey(9, 10)).resize(40);
  const SiftMatcher matcher;
  const FeatureAccess features = scene.Features(matcher);
  std::map<bool, Reconstruction> refined;
  std::map<bool, RefineSummary> summaries;
  for (const bool guided : {false, true}) {
    refined[guided] = scene.PerturbedWithout({9});
    RefineOptions options = LeftoverOptions();
    options.guided_matching = guided;  // after round 1 for the merged images, and after PnP for the placed one
    summaries[guided] =
        RefineReconstruction(&refined[guided], scene.images, scene.matches, scene.Source(), options, {}, features);
    REQUIRE(summaries[guided].applied);
    REQUIRE(summaries[guided].registered_images == std::vector<image_t>{9});
  }
  size_t without = 0, with = 0;
  for (const SparsePoint& point : refined[false].sparse_points) {
    for (const PointObservation& observation : point.track) without += observation.image_id == 9 ? 1 : 0;
  }
  for (const SparsePoint& point : refined[true].sparse_points) {
    for (const PointObservation& observation : point.track) with += observation.image_id == 9 ? 1 : 0;
  }
  const auto centre_error = [&](const Reconstruction& reconstruction) {
    const TrajectoryError error = scene.Trajectory(reconstruction);
    const Eigen::Vector3d centre = error.reference_from_estimate * reconstruction.FindImage(9)->ProjectionCenter();
    return (centre - scene.truth[9].Inverse().translation).norm();
  };
  const double error_without = centre_error(refined[false]), error_with = centre_error(refined[true]);
  CAPTURE(without, with, error_without, error_with);
  // PnP's 40 inliers alone, or with the tracks its guided matches extend (every image here sees
  // about 1,000 points), which hold it where its neighbours' points put it.
  CHECK(without <= 40);
  CHECK(with > 200);
  CHECK(error_with < 0.05);
  CHECK(error_with < error_without);
  refined[true].Check();
}

TEST_CASE("global refinement: a leftover whose verified matches give no pose is matched with near images",
          "[refine]") {
  Scene scene(0.3);
  // Image 9 keeps one verified pair, with 10, whose 60 matches all pair the wrong keypoints (each
  // of 9's with the keypoint of another match): they reach 60 triangulated points and no pose.
  for (image_t other = 0; other < scene.truth.size(); ++other) {
    if (other != 10) scene.matches.erase(PairKey(9, other));
  }
  scene.Mismatch(9, 10, 60);
  const auto merged = [&] { return scene.PerturbedWithout({9}); };
  const SiftMatcher matcher;
  const FeatureAccess features = scene.Features(matcher);
  const RefineOptions options = LeftoverOptions();
  Reconstruction plain = merged();
  const RefineSummary without = RefineReconstruction(&plain, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(without.unplaced.size() == 1);
  CHECK(without.unplaced[0].first == 9);
  CHECK_THAT(without.unplaced[0].second, Catch::Contains("of its 60 correspondences"));
  CHECK(without.leftover_spatial_pairs == 0);
  // With the features its ten nearest images in capture order are matched too: placed.
  Reconstruction near = merged();
  const RefineSummary with =
      RefineReconstruction(&near, scene.images, scene.matches, scene.Source(), options, {}, features);
  INFO("unplaced: " << (with.unplaced.empty() ? std::string("none") : with.unplaced[0].second));
  CHECK(with.registered_images == std::vector<image_t>{9});
  CHECK(with.leftover_spatial_pairs == 10);
  const RegisteredImage* nine = near.FindImage(9);
  REQUIRE(nine != nullptr);
  // In the truth's frame (the adjustment's gauge is the perturbed model's, 0.1 m off).
  const Eigen::Vector3d centre = scene.Trajectory(near).reference_from_estimate * nine->ProjectionCenter();
  CHECK((centre - scene.truth[9].Inverse().translation).norm() < 0.05);
  near.Check();
}

TEST_CASE("global refinement: with GPS a leftover reaching few points is placed where its GPS agrees", "[refine]") {
  Scene scene(0.3);
  // Image 9 keeps one verified pair, with 10, and 20 of its matches: below the 30 PnP needs.
  for (image_t other = 0; other < scene.truth.size(); ++other) {
    if (other != 10) scene.matches.erase(PairKey(9, other));
  }
  scene.matches.at(PairKey(9, 10)).resize(20);
  const auto merged = [&] { return scene.PerturbedWithout({9}); };
  const PositionPriors gps = scene.NoisyGps(0.5, 5);
  const RefineOptions options = LeftoverOptions();
  // No GPS: 30 needed.
  Reconstruction plain = merged();
  const RefineSummary without = RefineReconstruction(&plain, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(without.unplaced.size() == 1);
  CHECK(without.unplaced[0].second == "20 of its verified matches reach triangulated points, 30 needed");
  CHECK(without.gps_checked_images.empty());
  // GPS where the image was: placed, and said to be placed on the GPS check.
  Reconstruction near = merged();
  const RefineSummary with = RefineReconstruction(&near, scene.images, scene.matches, scene.Source(), options, gps);
  INFO("unplaced: " << (with.unplaced.empty() ? std::string("none") : with.unplaced[0].second));
  REQUIRE(with.applied);
  CHECK(with.registered_images == std::vector<image_t>{9});
  CHECK(with.gps_checked_images == std::vector<image_t>{9});
  const RegisteredImage* nine = near.FindImage(9);
  REQUIRE(nine != nullptr);
  // The GPS now holds the gauge (0.1 m off the truth): every centre, 9's too, where the truth
  // puts it once the frames are aligned.
  const TrajectoryError error = scene.Trajectory(near);
  CHECK(error.num_cameras == 24);
  CHECK(error.max < 0.06);
  near.Check();
  // Its GPS 40 m away from where its points put it: refused, with the distance.
  PositionPriors far = gps;
  far.positions[9] += Eigen::Vector3d(30, 0, 26);
  Reconstruction refused = merged();
  const RefineSummary away = RefineReconstruction(&refused, scene.images, scene.matches, scene.Source(), options, far);
  REQUIRE(away.unplaced.size() == 1);
  CHECK_THAT(away.unplaced[0].second, Catch::Contains("its pose agrees with 20 of 20 correspondences, 40.") &&
                                          Catch::Contains("m from its GPS position (2."));
  CHECK(away.registered_images.empty());
  CHECK(refused.FindImage(9) == nullptr);
  // GPS outside the components' frame (not georeferenced), or the check off: 30 needed again.
  for (int variant = 0; variant < 2; ++variant) {
    PositionPriors other = gps;
    RefineOptions other_options = options;
    if (variant == 0) other.components.clear();
    if (variant == 1) other_options.min_gps_registration_inliers = 0;
    Reconstruction model = merged();
    const RefineSummary held =
        RefineReconstruction(&model, scene.images, scene.matches, scene.Source(), other_options, other);
    REQUIRE(held.unplaced.size() == 1);
    CHECK(held.unplaced[0].second == "20 of its verified matches reach triangulated points, 30 needed");
  }

  // Enough agreeing points (40) but under a quarter of the correspondences (wrong matches with
  // image 11 swamp them, as the near images' unverified ones can): refused without GPS, placed
  // with it.
  Scene crowd(0.3);
  for (image_t other = 0; other < crowd.truth.size(); ++other) {
    if (other != 10 && other != 11) crowd.matches.erase(PairKey(9, other));
  }
  crowd.matches.at(PairKey(9, 10)).resize(40);
  crowd.Mismatch(9, 11, 230);
  const auto crowd_merged = [&] { return crowd.PerturbedWithout({9}); };
  Reconstruction unsure = crowd_merged();
  const RefineSummary few = RefineReconstruction(&unsure, crowd.images, crowd.matches, crowd.Source(), options);
  REQUIRE(few.unplaced.size() == 1);
  CHECK_THAT(few.unplaced[0].second, Catch::StartsWith("its pose agrees with 4"));
  Reconstruction vouched = crowd_merged();
  const RefineSummary crowded =
      RefineReconstruction(&vouched, crowd.images, crowd.matches, crowd.Source(), options, gps);
  INFO("unplaced: " << (crowded.unplaced.empty() ? std::string("none") : crowded.unplaced[0].second));
  CHECK(crowded.gps_checked_images == std::vector<image_t>{9});
  CHECK(crowd.Trajectory(vouched).max < 0.06);

  RefineOptions bad;
  bad.min_gps_registration_inliers = 3;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("min_gps_registration_inliers"));
}

TEST_CASE("global refinement: pose-guided matching joins the pairs the graph left out into longer tracks",
          "[refine]") {
  Scene scene(0.3);
  // The graph verified only neighbours along a row and across one row, and found 40% of their
  // matches (as SIFT's ratio test over a whole image does): tracks are short and broken.
  const auto neighbours = [](image_t a, image_t b) {
    const int ra = static_cast<int>(a) / 6, ca = static_cast<int>(a) % 6;
    const int rb = static_cast<int>(b) / 6, cb = static_cast<int>(b) % 6;
    return std::abs(ra - rb) + std::abs(ca - cb) == 1;
  };
  PairInlierMatches sparse;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> keep(0, 1);
  for (const auto& [key, list] : scene.matches) {
    if (!neighbours(static_cast<image_t>(key >> 32), static_cast<image_t>(key & 0xffffffffu))) continue;
    std::vector<std::pair<uint32_t, uint32_t>>& kept = sparse[key];
    for (const auto& match : list) {
      if (keep(rng) < 0.4) kept.push_back(match);
    }
  }
  REQUIRE(sparse.size() < scene.matches.size() / 2);
  const SiftMatcher matcher;
  const FeatureAccess features = scene.Features(matcher);
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = false;
  const auto mean_track = [](const Reconstruction& model) {
    size_t observations = 0;
    for (const SparsePoint& point : model.sparse_points) observations += point.track.size();
    return static_cast<double>(observations) / static_cast<double>(model.sparse_points.size());
  };
  Reconstruction plain = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  const RefineSummary without = RefineReconstruction(&plain, scene.images, sparse, scene.Source(), options);
  Reconstruction guided = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  const RefineSummary with =
      RefineReconstruction(&guided, scene.images, sparse, scene.Source(), options, {}, features);
  REQUIRE(without.applied);
  REQUIRE(with.applied);
  CHECK(without.guided.candidate_pairs == 0);  // no features: no pose-guided matching
  INFO("guided: " << with.guided.matched_pairs << " of " << with.guided.candidate_pairs << " pairs, "
                  << with.guided.matches << " matches; mean track " << mean_track(plain) << " -> "
                  << mean_track(guided));
  // Every pair the model says overlaps enough and the graph left out (the diagonals and the
  // images two apart) is tried, and nearly all give matches.
  CHECK(with.guided.candidate_pairs > 40);
  for (const auto& [key, list] : sparse) CHECK(list.size() > 0);
  CHECK(with.guided.matched_pairs >= with.guided.candidate_pairs * 9 / 10);
  CHECK(with.guided.failed_images == 0);
  CHECK(with.tracks.inconsistent_tracks == 0);
  CHECK(mean_track(guided) > 1.3 * mean_track(plain));
  CHECK(with.observations > 1.3 * without.observations);
  // The tracks join true correspondences only: every observation of a point is of one 3-D point.
  size_t mixed = 0;
  for (const SparsePoint& point : guided.sparse_points) {
    const int first = scene.point_of_keypoint[point.track[0].image_id][point.track[0].keypoint];
    for (const PointObservation& observation : point.track) {
      mixed += scene.point_of_keypoint[observation.image_id][observation.keypoint] != first ? 1 : 0;
    }
  }
  CHECK(mixed == 0);
  CHECK(with.final_rmse_px < 0.4);
  CHECK(scene.Ate(guided) <= scene.Ate(plain) * 1.05);
  CHECK(scene.Ate(guided) < 0.03);
  guided.Check();

  // Each point holds at least two keypoints of the graph's matches: a guided match between two
  // keypoints that observe no triangulated point starts no track (guided_new_tracks, off by
  // default). With it on, such tracks come in.
  std::set<std::pair<image_t, uint32_t>> verified;
  for (const auto& [key, list] : sparse) {
    for (const auto& [ka, kb] : list) {
      verified.emplace(static_cast<image_t>(key >> 32), ka);
      verified.emplace(static_cast<image_t>(key & 0xffffffffu), kb);
    }
  }
  const auto new_tracks = [&](const Reconstruction& model) {
    size_t count = 0;
    for (const SparsePoint& point : model.sparse_points) {
      size_t from_graph = 0;
      for (const PointObservation& o : point.track) from_graph += verified.count({o.image_id, o.keypoint});
      count += from_graph < 2 ? 1 : 0;
    }
    return count;
  };
  REQUIRE_FALSE(RefineOptions().guided_new_tracks);
  CHECK(new_tracks(guided) == 0);
  RefineOptions with_new = options;
  with_new.guided_new_tracks = true;
  Reconstruction opened = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  const RefineSummary open_summary =
      RefineReconstruction(&opened, scene.images, sparse, scene.Source(), with_new, {}, features);
  REQUIRE(open_summary.applied);
  CHECK(new_tracks(opened) > 20);  // 80 here
  CHECK(open_summary.guided.matches > with.guided.matches);

  // The round before pose-guided matching stops at first_round_iterations (Ceres counts the
  // starting point as one); without that matching the first round has the whole cap.
  CHECK(without.rounds[0].iterations > 3);
  options.first_round_iterations = 2;
  Reconstruction capped = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  const RefineSummary short_first =
      RefineReconstruction(&capped, scene.images, sparse, scene.Source(), options, {}, features);
  REQUIRE(short_first.applied);
  CHECK(short_first.rounds[0].iterations <= 3);
  CHECK(short_first.guided.matched_pairs >= short_first.guided.candidate_pairs * 9 / 10);
  CHECK(scene.Ate(capped) < 0.03);
  RefineOptions negative = options;
  negative.first_round_iterations = -1;
  CHECK_THROWS_WITH(negative.Check(), Catch::Contains("first_round_iterations must be >= 0"));
  options.first_round_iterations = RefineOptions().first_round_iterations;

  // An image whose features cannot be read loses its guided pairs only; one round: none tried.
  const FeatureAccess failing{[&](image_t id) {
                                if (id == 9) throw std::runtime_error("9.jpg: damaged");
                                return features.features(id);
                              },
                              &matcher};
  Reconstruction partial = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  const RefineSummary damaged =
      RefineReconstruction(&partial, scene.images, sparse, scene.Source(), options, {}, failing);
  CHECK(damaged.applied);
  CHECK(damaged.guided.failed_images == 1);
  CHECK_THAT(damaged.message, Catch::Contains("features of 1 images could not be read"));
  CHECK(damaged.guided.matched_pairs < with.guided.matched_pairs);
  CHECK(damaged.guided.matched_pairs > with.guided.matched_pairs / 2);
  // A matcher that throws on some pairs (a learned one refusing keypoints) loses those pairs only.
  struct Refusing : SiftMatcher {
    std::vector<FeatureMatch> MatchGuided(const ImageFeatures& a, const ImageFeatures& b,
                                          const GuidedMatchingPrior& prior) const override {
      if (calls++ % 3 == 0) throw std::runtime_error("keypoints must lie inside the image");
      return SiftMatcher::MatchGuided(a, b, prior);
    }
    mutable std::atomic<int> calls{0};
  } refusing;
  const FeatureAccess refused{features.features, &refusing};
  Reconstruction survived = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  const RefineSummary refusals =
      RefineReconstruction(&survived, scene.images, sparse, scene.Source(), options, {}, refused);
  CHECK(refusals.applied);
  CHECK(refusals.guided.failed_pairs == static_cast<size_t>(refusing.calls.load() + 2) / 3);
  CHECK(refusals.guided.failed_pairs > 10);
  CHECK(refusals.guided.matched_pairs < with.guided.matched_pairs);
  CHECK(refusals.guided.matched_pairs + refusals.guided.failed_pairs >= with.guided.matched_pairs * 9 / 10);
  CHECK(scene.Ate(survived) < 0.03);
  // Fewer neighbours: each image is tried with at most two.
  RefineOptions few = options;
  few.guided_neighbors = 2;
  Reconstruction narrow = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  const RefineSummary fewer = RefineReconstruction(&narrow, scene.images, sparse, scene.Source(), few, {}, features);
  CHECK(fewer.guided.candidate_pairs > 0);
  CHECK(fewer.guided.candidate_pairs <= 2 * scene.truth.size());
  CHECK(fewer.guided.matched_pairs > 0);
  options.rounds = 1;
  Reconstruction single = scene.Perturbed(0.1, 0.1, scene.camera.k1);
  CHECK(RefineReconstruction(&single, scene.images, sparse, scene.Source(), options, {}, features)
            .guided.candidate_pairs == 0);
  RefineOptions bad;
  bad.guided_max_epipolar_px = 0;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("guided_max_epipolar_px"));
}

TEST_CASE("global refinement: an image no verified pair reaches is matched by its pose, one a few points reach is held "
          "and placed again",
          "[refine]") {
  Scene scene(0.3);
  const image_t lone = 9;  // as a rescue chunk places an image alone in its graph component
  // The lone image's centre error after the Sim(3) fit of all centres to the truth (its wrong GPS
  // fix also moves the whole model a little, as one of 24 weak priors).
  const auto centre_error = [&](const Reconstruction& model) {
    const Sim3d fit = scene.Trajectory(model).reference_from_estimate;
    for (const RegisteredImage& image : model.images) {
      if (image.image_id == lone) return (fit * image.ProjectionCenter() - scene.truth[lone].Inverse().translation).norm();
    }
    return -1.0;
  };
  const auto observations_of_lone = [&](const Reconstruction& model) {
    size_t count = 0;
    for (const SparsePoint& point : model.sparse_points) {
      for (const PointObservation& element : point.track) count += element.image_id == lone;
    }
    return count;
  };
  // The other images' GPS is exact, the lone image's 4 m off.
  PositionPriors priors = scene.NoisyGps(0.0, 1);
  priors.positions[lone] += Eigen::Vector3d(4.0, 0.0, 0.0);
  const SiftMatcher matcher;
  const FeatureAccess features = scene.Features(matcher);
  RefineOptions options;
  options.num_threads = 2;
  options.refine_distortion = false;
  const auto merged = [&]() {
    Reconstruction model = scene.Perturbed(0.05, 0.05, scene.camera.k1);
    RegisteredImage& image = model.images[lone];
    image.cam_from_world.translation -= image.cam_from_world.rotation * Eigen::Vector3d(0.15, 0.0, 0.0);
    return model;
  };
  const double merged_error = centre_error(merged());
  REQUIRE(merged_error > 0.12);

  // No verified pair: after the first round it observes no point, and pose-guided matching pairs
  // it with the images whose points it sees.
  PairInlierMatches without_lone = scene.matches;
  for (auto it = without_lone.begin(); it != without_lone.end();) {
    it = (it->first >> 32) == lone || (it->first & 0xffffffffu) == lone ? without_lone.erase(it) : std::next(it);
  }
  Reconstruction matched = merged();
  const RefineSummary guided = RefineReconstruction(&matched, scene.images, without_lone, scene.Source(), options,
                                                    priors, features);
  REQUIRE(guided.applied);
  INFO("guided pairs " << guided.guided.matched_pairs << " of " << guided.guided.candidate_pairs << ", lone image "
                       << observations_of_lone(matched) << " observations, " << merged_error << " -> "
                       << centre_error(matched) << " m");
  CHECK(observations_of_lone(matched) >= 100);
  CHECK(centre_error(matched) < 0.03);

  // Three verified matches and no pose-guided matching: three points cannot hold the pose against
  // its prior, so the pose is kept and the round says so.
  PairInlierMatches three = without_lone;
  const auto& pair = scene.matches.at(PairKey(lone - 1, lone));
  three[PairKey(lone - 1, lone)] = {pair.begin(), pair.begin() + 3};
  options.guided_matching = false;
  Reconstruction held = merged();
  const RefineSummary kept = RefineReconstruction(&held, scene.images, three, scene.Source(), options, priors);
  REQUIRE(kept.applied);
  CHECK(kept.rounds.at(0).held_images == 1);
  // Held through the rounds, then moved as the 10 images nearest it (of its chunk where it has
  // three or more) moved: the similarity from their merged centres to their refined ones.
  const auto followed = [&](const Reconstruction& before, const Reconstruction& after) {
    const RegisteredImage& image = before.images[lone];
    std::vector<std::pair<double, size_t>> near;
    for (size_t j = 0; j < before.images.size(); ++j) {
      if (j != lone && before.images[j].source_chunk == image.source_chunk) {
        near.emplace_back((before.images[j].ProjectionCenter() - image.ProjectionCenter()).squaredNorm(), j);
      }
    }
    std::sort(near.begin(), near.end());
    Points3d source(10, 3), target(10, 3);
    for (Eigen::Index n = 0; n < 10; ++n) {
      source.row(n) = before.images[near[n].second].ProjectionCenter().transpose();
      target.row(n) = after.FindImage(before.images[near[n].second].image_id)->ProjectionCenter().transpose();
    }
    Sim3SolverOptions closed_form;
    closed_form.kernel = RobustKernel::kNone;
    closed_form.confidence_threshold_ratio = 0;
    return Sim3Solver(closed_form).Solve(source, target, Eigen::VectorXd()).target_from_source *
           image.ProjectionCenter();
  };
  CHECK((held.FindImage(lone)->ProjectionCenter() - followed(merged(), held)).norm() < 1e-6);
  // A chunk the merge placed 0.7 m off (rows 0-1, the lone image's; rows 2-3 another chunk): the
  // refinement moves its images back, and the held image comes with them.
  const auto misplaced = [&]() {
    Reconstruction model = merged();
    for (RegisteredImage& image : model.images) {
      image.source_chunk = image.image_id < 12 ? 1 : 2;
      if (image.source_chunk != 1) continue;
      const Eigen::Vector3d centre = image.ProjectionCenter() + Eigen::Vector3d(0.4, 0.0, 0.6);
      image.cam_from_world.translation = -(image.cam_from_world.rotation * centre);
    }
    return model;
  };
  Reconstruction moved_back = misplaced();
  const RefineSummary chunk_summary =
      RefineReconstruction(&moved_back, scene.images, three, scene.Source(), options, priors);
  REQUIRE(chunk_summary.applied);
  INFO("misplaced chunk: " << centre_error(misplaced()) << " -> " << centre_error(moved_back) << " m");
  CHECK(centre_error(misplaced()) > 0.35);
  CHECK(centre_error(moved_back) < 0.5 * centre_error(misplaced()));
  CHECK((moved_back.FindImage(lone)->ProjectionCenter() - followed(misplaced(), moved_back)).norm() < 1e-6);
  // Nor can they place it again (no features to match it with its near images): it is named.
  CHECK(kept.replaced_images.empty());
  REQUIRE(kept.weak_images.size() == 1);
  CHECK(kept.weak_images[0].first == lone);
  CHECK_THAT(kept.weak_images[0].second, Catch::Contains("3 of its verified matches reach triangulated points"));
  // With the features it is placed again after the rounds, from its near images' matches.
  Reconstruction again = merged();
  const RefineSummary replaced =
      RefineReconstruction(&again, scene.images, three, scene.Source(), options, priors, features);
  REQUIRE(replaced.applied);
  CHECK(replaced.replaced_images == std::vector<image_t>{lone});
  CHECK(replaced.registered_images.empty());
  CHECK(replaced.weak_images.empty());
  CHECK(observations_of_lone(again) >= 100);
  CHECK(centre_error(again) < 0.03);
  CHECK(again.images.size() == scene.truth.size());
  // A model without tracks (no graph, as the window baselines run) has nothing to place them on:
  // no image is matched again.
  Reconstruction untracked = merged();
  const RefineSummary none = RefineReconstruction(&untracked, scene.images, {}, scene.Source(), options, priors, features);
  CHECK(none.replaced_images.empty());
  CHECK(none.weak_images.empty());
  CHECK(none.leftover_spatial_pairs == 0);
  options.min_image_observations = 0;  // off: the prior pulls it towards the wrong fix
  Reconstruction pulled = merged();
  const RefineSummary free = RefineReconstruction(&pulled, scene.images, three, scene.Source(), options, priors);
  REQUIRE(free.applied);
  CHECK(free.rounds.at(0).held_images == 0);
  CHECK(centre_error(pulled) > 2 * merged_error);
  options.min_image_observations = -1;
  CHECK_THROWS_WITH(options.Check(), Catch::Contains("min_image_observations"));
}

TEST_CASE("global refinement: the leftovers' round adjusts the placed image with its neighbours and holds the rest",
          "[refine]") {
  Scene scene(0.3);
  RefineOptions options;
  options.num_threads = 1;  // the same steps in every run, so held poses compare exactly
  options.refine_distortion = false;
  const auto without_image_7 = [&]() {
    Reconstruction reconstruction = scene.Perturbed(0.1, 0.1, scene.camera.k1);
    reconstruction.images.erase(reconstruction.images.begin() + 7);
    reconstruction.components[0].num_images = reconstruction.images.size();
    return reconstruction;
  };
  // The rounds alone: the poses the leftovers' round starts from.
  Reconstruction rounds_only = without_image_7();
  options.register_leftovers = false;
  REQUIRE(RefineReconstruction(&rounds_only, scene.images, scene.matches, scene.Source(), options).applied);

  options.register_leftovers = true;
  options.leftover_neighbors = 3;
  Reconstruction local = without_image_7();
  const RefineSummary summary = RefineReconstruction(&local, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(summary.applied);
  CHECK(summary.registered_images == std::vector<image_t>{7});
  REQUIRE(summary.rounds.size() == 3);
  CHECK(summary.rounds[0].local_images == 0);
  CHECK(summary.rounds[2].local_images == 4);  // image 7 and its three neighbours
  for (const RefineRound& round : summary.rounds) {  // each converged, and says how
    CHECK_FALSE(round.failed);
    CHECK_FALSE(round.stopped_early);
    CHECK_THAT(round.solver_message, Catch::Contains("tolerance") || Catch::Contains("Maximum number of iterations"));
  }
  size_t moved = 0;
  for (const RegisteredImage& image : rounds_only.images) {
    const RegisteredImage* after = local.FindImage(image.image_id);
    REQUIRE(after != nullptr);
    const double change = (after->cam_from_world.translation - image.cam_from_world.translation).norm() +
                          after->cam_from_world.rotation.angularDistance(image.cam_from_world.rotation);
    moved += change > 1e-12 ? 1 : 0;
    CHECK(after->camera.fx == image.camera.fx);  // intrinsics held
  }
  CHECK(moved == 3);
  CHECK(scene.Ate(local) < 0.03);  // image 7 included

  // -1: the whole model in that round, as before.
  options.leftover_neighbors = -1;
  Reconstruction whole = without_image_7();
  const RefineSummary all = RefineReconstruction(&whole, scene.images, scene.matches, scene.Source(), options);
  REQUIRE(all.rounds.size() == 3);
  CHECK(all.rounds[2].local_images == 0);
  CHECK(scene.Ate(whole) < 0.03);
  // Both hold the same gauge (the rounds before are the same), so image 7 lands in one place.
  REQUIRE(whole.FindImage(7) != nullptr);
  CHECK((whole.FindImage(7)->cam_from_world.Inverse().translation -
         local.FindImage(7)->cam_from_world.Inverse().translation).norm() < 0.02);
  RefineOptions bad;
  bad.leftover_neighbors = -2;
  CHECK_THROWS_WITH(bad.Check(), Catch::Contains("leftover_neighbors must be >= -1"));
}

}  // namespace g3ar
