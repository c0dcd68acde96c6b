// The Sim(3) pose graph (merge/pose_graph.h): exact loop measurements pull perturbed poses back
// to the truth, noisy ones spread a chain's drift around the loop, bad input is refused; and the
// assembler's refinement option on a ring of chunks.
#include <cmath>
#include <random>

#include <catch2/catch.hpp>

#include "g3ar/estimators/pose_graph.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

Sim3d RandomSim3(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const Eigen::Vector3d translation = testing::Draw3(unit, rng) * 10.0;  // GCC's order (testing::Draw3)
  const Eigen::Quaterniond rotation = testing::RandomRotation(rng);
  return Sim3d(std::exp(0.6 * unit(rng)), rotation, translation);
}

// A small perturbation: rotation of `angle` radians about a random axis, translation of
// `shift` in a random direction, scale by exp(log_scale).
Sim3d Perturbation(std::mt19937_64& rng, double angle, double shift, double log_scale) {
  std::normal_distribution<double> normal(0.0, 1.0);
  const Eigen::Vector3d axis = testing::Draw3(normal, rng).normalized();
  const Eigen::Vector3d direction = testing::Draw3(normal, rng).normalized();
  const double step = shift * normal(rng);  // the arguments in GCC's order (testing::Draw3)
  const double turn = angle * normal(rng);
  return Sim3d(std::exp(log_scale * normal(rng)), Eigen::Quaterniond(Eigen::AngleAxisd(turn, axis)), step * direction);
}

struct PoseError {
  double rotation = 0, translation = 0, log_scale = 0;  // worst over the nodes
};

PoseError WorstError(const std::vector<Sim3d>& poses, const std::vector<Sim3d>& truth) {
  PoseError error;
  for (size_t k = 0; k < poses.size(); ++k) {
    error.rotation = std::max(error.rotation, poses[k].rotation.angularDistance(truth[k].rotation));
    error.translation = std::max(error.translation, (poses[k].translation - truth[k].translation).norm());
    error.log_scale = std::max(error.log_scale, std::abs(std::log(poses[k].scale / truth[k].scale)));
  }
  return error;
}

// A ring of n nodes with chords every 3 nodes: the measurements of the true poses, each times
// `noise` (identity when noise is zero).
std::vector<PoseGraphEdge> RingEdges(const std::vector<Sim3d>& truth, std::mt19937_64& rng, double noise) {
  const uint32_t n = static_cast<uint32_t>(truth.size());
  std::vector<PoseGraphEdge> edges;
  const auto add = [&](uint32_t parent, uint32_t child) {
    Sim3d measured = truth[parent].Inverse() * truth[child];
    if (noise > 0) measured = measured * Perturbation(rng, noise, 10 * noise, noise);
    edges.push_back({parent, child, measured, 10.0, 1.0});
  };
  for (uint32_t k = 0; k < n; ++k) add(k, (k + 1) % n);
  for (uint32_t k = 0; k + 3 < n; k += 3) add(k, k + 3);
  return edges;
}

}  // namespace

TEST_CASE("pose graph: exact loop measurements bring perturbed poses back to the truth") {
  std::mt19937_64 rng(7);
  std::vector<Sim3d> truth;
  for (int k = 0; k < 12; ++k) truth.push_back(RandomSim3(rng));
  const std::vector<PoseGraphEdge> edges = RingEdges(truth, rng, 0.0);
  std::vector<Sim3d> poses = truth;
  for (size_t k = 1; k < poses.size(); ++k) poses[k] = poses[k] * Perturbation(rng, 0.05, 0.5, 0.05);
  std::vector<uint8_t> fixed(truth.size(), 0);
  fixed[0] = 1;
  const PoseError before = WorstError(poses, truth);
  REQUIRE(before.rotation > 0.01);
  PoseGraphOptions options;
  options.huber = 0;
  const PoseGraphSummary summary = RefinePoseGraph(edges, fixed, &poses, options);
  REQUIRE(summary.edges == edges.size());
  REQUIRE(summary.fixed_nodes == 1);
  REQUIRE(summary.final_cost < 1e-12);
  REQUIRE(summary.initial_cost > 1e-4);
  const PoseError after = WorstError(poses, truth);
  REQUIRE(after.rotation < 1e-6);
  REQUIRE(after.translation < 1e-5);
  REQUIRE(after.log_scale < 1e-6);
  REQUIRE((poses[0].translation - truth[0].translation).norm() == 0.0);  // the fixed node stays
}

TEST_CASE("pose graph: a chain's drift is spread around the loop by noisy measurements") {
  std::mt19937_64 rng(8);
  std::vector<Sim3d> truth;
  for (int k = 0; k < 16; ++k) truth.push_back(RandomSim3(rng));
  const std::vector<PoseGraphEdge> edges = RingEdges(truth, rng, 0.01);
  // Initial poses composed along the chain 0 -> 1 -> ... (a spanning tree): drift grows along it.
  std::vector<Sim3d> poses(truth.size());
  poses[0] = truth[0];
  for (size_t k = 1; k < truth.size(); ++k) poses[k] = poses[k - 1] * edges[k - 1].parent_from_child;
  std::vector<uint8_t> fixed(truth.size(), 0);
  fixed[0] = 1;
  const PoseError before = WorstError(poses, truth);
  const PoseGraphSummary summary = RefinePoseGraph(edges, fixed, &poses);
  const PoseError after = WorstError(poses, truth);
  REQUIRE(summary.final_cost < summary.initial_cost);
  REQUIRE(after.rotation < 0.7 * before.rotation);
  REQUIRE(after.translation < 0.7 * before.translation);
}

TEST_CASE("pose graph: bad input is refused, untouched nodes keep their poses") {
  std::vector<Sim3d> poses(3);
  std::vector<uint8_t> fixed = {1, 0, 0};
  const Sim3d shift(1.0, Eigen::Quaterniond::Identity(), Eigen::Vector3d(1, 0, 0));
  REQUIRE_THROWS_WITH(RefinePoseGraph({{0, 5, shift, 1.0, 1.0}}, fixed, &poses), Contains("outside the 3 nodes"));
  REQUIRE_THROWS_WITH(RefinePoseGraph({}, {1, 0}, &poses), Contains("3 poses but 2 fixed"));
  Sim3d broken = shift;
  broken.translation.x() = NAN;
  REQUIRE_THROWS_WITH(RefinePoseGraph({{0, 1, broken, 1.0, 1.0}}, fixed, &poses), Contains("not finite"));
  REQUIRE_THROWS_WITH(RefinePoseGraph({{0, 1, shift, 0.0, 1.0}}, fixed, &poses), Contains("not positive"));
  PoseGraphOptions bad;
  bad.max_iterations = 0;
  REQUIRE_THROWS_WITH(RefinePoseGraph({}, fixed, &poses, bad), Contains("max_iterations"));
  // One edge 0 -> 1: node 1 moves to the measurement, node 2 (no edge) stays.
  const PoseGraphSummary summary = RefinePoseGraph({{0, 1, shift, 1.0, 1.0}}, fixed, &poses);
  REQUIRE(summary.edges == 1);
  REQUIRE((poses[1].translation - Eigen::Vector3d(1, 0, 0)).norm() < 1e-8);
  REQUIRE(poses[2].translation.norm() == 0.0);
}
