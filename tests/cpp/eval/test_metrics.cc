#include <fstream>
#include <random>

#include <catch2/catch.hpp>

#include "g3ar/eval/kd_tree.h"
#include "g3ar/eval/metrics.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

// Octahedron vertices x_i; the perturbation d_i moves the four equatorial vertices by +-0.1 in z
// in a saddle pattern: sum d_i = 0, sum d_i x_i^T = 0 and sum x_i . d_i = 0. Aligning the
// perturbed estimate y_i = x_i + d_i onto the truth, Umeyama's cross-covariance is sum x x^T, so
// R = I, t = 0 and s = sum|x|^2 / sum|y|^2 = 6 / 6.04, and the errors are |s y_i - x_i|:
// a = 1 - s on the two polar vertices, b = sqrt((1 - s)^2 + (0.1 s)^2) on the four others.
struct HandComputed {
  double s = 6.0 / 6.04;
  double a = 1.0 - s;
  double b = std::sqrt((1.0 - s) * (1.0 - s) + 0.01 * s * s);
  double rmse = std::sqrt((2 * a * a + 4 * b * b) / 6);
  double mean = (2 * a + 4 * b) / 6;
};
Points3d Octahedron() {
  Points3d points(6, 3);
  points << 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1;
  return points;
}

Points3d Perturbed(const Points3d& points) {
  Points3d out = points;
  out(0, 2) += 0.1;
  out(1, 2) += 0.1;
  out(2, 2) -= 0.1;
  out(3, 2) -= 0.1;
  return out;
}

}  // namespace

TEST_CASE("ATE of a known perturbed trajectory equals the hand computation") {
  std::mt19937_64 rng(3);
  const Sim3d estimate_from_truth = testing::RandomSim3(rng);
  const Points3d truth = Octahedron();
  const Points3d estimate = estimate_from_truth.TransformPoints(Perturbed(truth));
  const TrajectoryError ate = ComputeAte(estimate, truth);
  const HandComputed hand;
  REQUIRE(ate.rmse == Approx(hand.rmse).epsilon(1e-9));
  REQUIRE(ate.rmse == Approx(0.0813788).epsilon(1e-6));
  REQUIRE(ate.mean == Approx(hand.mean).epsilon(1e-9));
  REQUIRE(ate.median == Approx(hand.b).epsilon(1e-9));
  REQUIRE(ate.max == Approx(hand.b).epsilon(1e-9));
  REQUIRE(ate.reference_from_estimate.scale ==
          Approx(hand.s / estimate_from_truth.scale).epsilon(1e-9));
  REQUIRE_THROWS_WITH(ComputeAte(estimate.topRows(2), truth.topRows(2)), Contains("at least 3"));
}

TEST_CASE("pose evaluation: coverage, per-component alignment and rotation error") {
  std::mt19937_64 rng(4);
  const Points3d truth_centers = Octahedron();
  const Points3d perturbed = Perturbed(truth_centers);
  std::vector<RegisteredImage> reference;
  Reconstruction estimate;
  const Sim3d frame_a = testing::RandomSim3(rng);
  for (image_t id = 0; id < 6; ++id) {
    RegisteredImage truth;
    truth.image_id = id;
    truth.cam_from_world = Rigid3d(testing::RandomRotation(rng), Eigen::Vector3d::Zero());
    truth.cam_from_world.translation = -(truth.cam_from_world.rotation * Eigen::Vector3d(truth_centers.row(id).transpose()));
    reference.push_back(truth);
    // Estimated camera: perturbed centre, exact rotation, all in frame_a.
    Rigid3d cam_from_world = truth.cam_from_world;
    cam_from_world.translation = -(cam_from_world.rotation * Eigen::Vector3d(perturbed.row(id).transpose()));
    RegisteredImage image;
    image.image_id = id;
    image.cam_from_world = frame_a.TransformCameraPose(cam_from_world);
    if (id == 5) {  // 2 degrees of rotation error on one camera, same centre
      const Eigen::Vector3d center = image.ProjectionCenter();
      image.cam_from_world.rotation =
          Eigen::Quaterniond(Eigen::AngleAxisd(2.0 * M_PI / 180, Eigen::Vector3d::UnitX())) * image.cam_from_world.rotation;
      image.cam_from_world.translation = -(image.cam_from_world.rotation * center);
    }
    estimate.images.push_back(image);
  }
  // A reference camera that was not registered lowers coverage.
  RegisteredImage extra = reference.back();
  extra.image_id = 6;
  reference.push_back(extra);
  const PoseEvaluation evaluation = EvaluatePoses(estimate, reference);
  REQUIRE(evaluation.num_reference == 7);
  REQUIRE(evaluation.num_registered == 6);
  REQUIRE(evaluation.coverage == Approx(6.0 / 7.0));
  const HandComputed hand;
  REQUIRE(evaluation.ate_rmse == Approx(hand.rmse).epsilon(1e-9));
  REQUIRE(evaluation.ate_median == Approx(hand.b).epsilon(1e-9));
  REQUIRE(evaluation.rotation_error_max_deg == Approx(2.0).epsilon(1e-6));
  REQUIRE(evaluation.rotation_error_mean_deg == Approx(2.0 / 6).epsilon(1e-6));
  REQUIRE(evaluation.rotation_error_median_deg < 1e-6);

  // Move three cameras to a second component in another frame: each is aligned on its own.
  const Sim3d frame_b = testing::RandomSim3(rng);
  for (image_t id = 0; id < 3; ++id) {
    estimate.images[id].component = 1;
    estimate.images[id].cam_from_world =
        (frame_b * frame_a.Inverse()).TransformCameraPose(estimate.images[id].cam_from_world);
  }
  const PoseEvaluation split = EvaluatePoses(estimate, reference);
  REQUIRE(split.num_components == 2);
  REQUIRE(split.num_registered == 6);
  REQUIRE(split.ate_rmse < hand.rmse);  // two halves fit with more freedom than the whole
  const std::string json = PoseEvaluationToJson(split);
  REQUIRE(json.find("\"coverage\"") != std::string::npos);
  REQUIRE(json.find("\"rmse\"") != std::string::npos);
  REQUIRE(json.find("\"reference_from_estimate\"") != std::string::npos);
}

TEST_CASE("Chamfer-L1 is the symmetric mean of nearest-neighbour distances") {
  Points3d a(2, 3), b(3, 3);
  a << 0, 0, 0, 1, 0, 0;
  b << 0, 0, 0.5, 1, 0, 0, 3, 0, 0;
  const ChamferDistance chamfer = ComputeChamferL1(a, b);
  REQUIRE(chamfer.accuracy == Approx(0.25));
  REQUIRE(chamfer.completeness == Approx((0.5 + 0 + 2) / 3));
  REQUIRE(chamfer.chamfer_l1 == Approx(0.5 * (0.25 + 2.5 / 3)));
  REQUIRE_THROWS_WITH(ComputeChamferL1(Points3d(0, 3), b), Contains("non-empty"));
  // Estimated points at 0, 1, 3 and 6 m from the reference's one point.
  Points3d near(4, 3), one(1, 3);
  near << 0, 0, 0, 1, 0, 0, 0, 3, 0, 0, 0, 6;
  one << 0, 0, 0;
  const ChamferDistance spread = ComputeChamferL1(near, one);
  CHECK(spread.accuracy == Approx(2.5));
  CHECK(spread.accuracy_median == Approx(3));  // the upper of the two middle values
  CHECK(spread.beyond_2m == Approx(0.5));
  CHECK(spread.beyond_5m == Approx(0.25));
  // Queries on a sample, searched against the whole other cloud: 2,000 points 0.1 m apart on a
  // line compared with themselves are 0 m off however few of them are asked (a thinned cloud
  // searched would put every second one 0.1 m off).
  Points3d line(2000, 3);
  for (Eigen::Index k = 0; k < line.rows(); ++k) line.row(k) << 0.1 * static_cast<double>(k), 0, 0;
  const ChamferDistance sampled = ComputeChamferL1(line, line, 2, 150);
  CHECK(sampled.accuracy == 0.0);
  CHECK(sampled.completeness == 0.0);
  Points3d shifted = line;
  shifted.col(1).setConstant(0.5);
  const ChamferDistance off = ComputeChamferL1(shifted, line, 2, 150);
  CHECK(off.accuracy == Approx(0.5));
  CHECK(off.accuracy_median == Approx(0.5));

  const auto dir = testing::FreshTempDir("metrics");
  WriteEvaluationJson(dir / "eval.json", PoseEvaluation{}, chamfer);
  std::ifstream stream(dir / "eval.json");
  const std::string text((std::istreambuf_iterator<char>(stream)), {});
  REQUIRE(text.find("\"chamfer_l1\": 0.5416666") != std::string::npos);
  REQUIRE(text.find("\"beyond_2m\": 0.0") != std::string::npos);
}

TEST_CASE("k-d tree nearest neighbours match brute force") {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> box(-10, 10);
  KdTree3::Points cloud(3000, 3), queries(500, 3);
  for (Eigen::Index i = 0; i < cloud.rows(); ++i) cloud.row(i) << box(rng), box(rng), 0.1 * box(rng);
  for (Eigen::Index i = 0; i < queries.rows(); ++i) queries.row(i) << box(rng), box(rng), box(rng);
  const KdTree3 tree(cloud);
  const Eigen::VectorXd distances = tree.NearestDistances(queries, 2);
  for (Eigen::Index q = 0; q < queries.rows(); ++q) {
    const double brute = (cloud.rowwise() - queries.row(q)).rowwise().norm().minCoeff();
    REQUIRE(distances[q] == Approx(brute).epsilon(1e-12));
  }
  // A compact cloud (a 0.01 m patch with many coincident points) and queries far from it, which
  // the cells' distances prune: still the brute-force answers.
  KdTree3::Points patch(5000, 3), far(200, 3);
  std::uniform_real_distribution<double> tiny(0, 0.01);
  for (Eigen::Index i = 0; i < patch.rows(); ++i) {
    if (i % 3 == 0) {
      patch.row(i) << 0.005, 0.005, 0;
    } else {
      patch.row(i) << tiny(rng), tiny(rng), 0;
    }
  }
  for (Eigen::Index i = 0; i < far.rows(); ++i) far.row(i) << 100 * box(rng), 100 * box(rng), box(rng);
  far.row(0) << 0.005, 0.005, 0;  // on the coincident points
  const KdTree3 compact(patch);
  const Eigen::VectorXd far_distances = compact.NearestDistances(far, 2);
  CHECK(far_distances[0] == 0.0);
  for (Eigen::Index q = 0; q < far.rows(); ++q) {
    const double brute = (patch.rowwise() - far.row(q)).rowwise().norm().minCoeff();
    REQUIRE(far_distances[q] == Approx(brute).epsilon(1e-12));
  }
}
