#include "g3ar/estimators/pose_graph.h"

#include <array>
#include <cmath>
#include <memory>

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include "g3ar/core/error.h"

namespace g3ar {
namespace {

// Node parameters: [log s], quaternion [x y z w] (Eigen's order), [t].
struct NodeParameters {
  double log_scale[1];
  double rotation[4];
  double translation[3];
};

struct EdgeResidual {
  EdgeResidual(const Sim3d& measured, double child_extent, const PoseGraphOptions& options, double weight)
      : inverse(measured.Inverse()), extent(child_extent), options(options), weight(weight) {}

  template <typename T>
  bool operator()(const T* parent_log_scale, const T* parent_rotation, const T* parent_translation,
                  const T* child_log_scale, const T* child_rotation, const T* child_translation, T* residual) const {
    using Quaternion = Eigen::Quaternion<T>;
    using Vector = Eigen::Matrix<T, 3, 1>;
    const Eigen::Map<const Quaternion> qi(parent_rotation), qj(child_rotation);
    const Eigen::Map<const Vector> ti(parent_translation), tj(child_translation);
    // P = world_from_parent^-1 * world_from_child.
    const T sp = exp(child_log_scale[0] - parent_log_scale[0]);
    const Quaternion qp = qi.conjugate() * qj;
    const Vector tp = (qi.conjugate() * (tj - ti)) * exp(-parent_log_scale[0]);
    // E = measured^-1 * P.
    const Quaternion qm = inverse.rotation.cast<T>();
    const Vector tm = inverse.translation.cast<T>();
    const T sm = T(inverse.scale);
    const T log_se = log(sm) + log(sp);
    const Quaternion qe = qm * qp;
    const Vector te = sm * (qm * tp) + tm;
    const T w = T(weight);
    residual[0] = w * T(options.scale_weight) * log_se;
    T angle_axis[3];
    const T q_wxyz[4] = {qe.w(), qe.x(), qe.y(), qe.z()};
    ceres::QuaternionToAngleAxis(q_wxyz, angle_axis);
    for (int k = 0; k < 3; ++k) residual[1 + k] = w * T(options.rotation_weight) * angle_axis[k];
    for (int k = 0; k < 3; ++k) residual[4 + k] = w * T(options.translation_weight / extent) * te[k];
    return true;
  }

  Sim3d inverse;
  double extent;
  PoseGraphOptions options;
  double weight;
};

bool Finite(const Sim3d& sim3) {
  return std::isfinite(sim3.scale) && sim3.scale > 0 && sim3.rotation.coeffs().allFinite() &&
         sim3.translation.allFinite();
}

}  // namespace

void PoseGraphOptions::Check() const {
  G3AR_CHECK_ARG(max_iterations >= 1, "pose graph: max_iterations must be >= 1, got {}", max_iterations);
  G3AR_CHECK_ARG(huber >= 0 && rotation_weight > 0 && translation_weight > 0 && scale_weight > 0,
                 "pose graph: huber must be >= 0 and the weights > 0");
}

PoseGraphSummary RefinePoseGraph(const std::vector<PoseGraphEdge>& edges, const std::vector<uint8_t>& fixed,
                                 std::vector<Sim3d>* world_from_node, const PoseGraphOptions& options) {
  options.Check();
  G3AR_CHECK_ARG(world_from_node != nullptr, "pose graph: no poses given");
  const size_t n = world_from_node->size();
  G3AR_CHECK_ARG(fixed.size() == n, "pose graph: {} poses but {} fixed flags", n, fixed.size());
  for (size_t i = 0; i < n; ++i) {
    G3AR_CHECK_ARG(Finite((*world_from_node)[i]), "pose graph: the initial pose of node {} is not finite", i);
  }
  PoseGraphSummary summary;
  summary.nodes = n;
  std::vector<NodeParameters> nodes(n);
  for (size_t i = 0; i < n; ++i) {
    const Sim3d& pose = (*world_from_node)[i];
    nodes[i].log_scale[0] = std::log(pose.scale);
    const Eigen::Quaterniond q = pose.rotation.normalized();
    std::copy(q.coeffs().data(), q.coeffs().data() + 4, nodes[i].rotation);
    std::copy(pose.translation.data(), pose.translation.data() + 3, nodes[i].translation);
    summary.fixed_nodes += fixed[i] != 0;
  }
  ceres::Problem problem;
  std::vector<uint8_t> used(n, 0);
  for (const PoseGraphEdge& edge : edges) {
    G3AR_CHECK_ARG(edge.parent < n && edge.child < n && edge.parent != edge.child,
                   "pose graph: edge {} -> {} outside the {} nodes", edge.child, edge.parent, n);
    G3AR_CHECK_ARG(Finite(edge.parent_from_child) && std::isfinite(edge.child_extent) && edge.child_extent > 0 &&
                       std::isfinite(edge.weight) && edge.weight > 0,
                   "pose graph: edge {} -> {} is not finite (or its extent or weight is not positive)", edge.child,
                   edge.parent);
    auto* cost = new ceres::AutoDiffCostFunction<EdgeResidual, 7, 1, 4, 3, 1, 4, 3>(
        new EdgeResidual(edge.parent_from_child, edge.child_extent, options, edge.weight));
    NodeParameters& p = nodes[edge.parent];
    NodeParameters& c = nodes[edge.child];
    problem.AddResidualBlock(cost, options.huber > 0 ? new ceres::HuberLoss(options.huber) : nullptr, p.log_scale,
                             p.rotation, p.translation, c.log_scale, c.rotation, c.translation);
    used[edge.parent] = used[edge.child] = 1;
    ++summary.edges;
  }
  for (size_t i = 0; i < n; ++i) {
    if (!used[i]) continue;
    problem.SetManifold(nodes[i].rotation, new ceres::EigenQuaternionManifold());
    if (fixed[i]) {
      problem.SetParameterBlockConstant(nodes[i].log_scale);
      problem.SetParameterBlockConstant(nodes[i].rotation);
      problem.SetParameterBlockConstant(nodes[i].translation);
    }
  }
  if (summary.edges == 0) return summary;
  ceres::Solver::Options solver;
  solver.minimizer_type = ceres::TRUST_REGION;
  solver.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver.linear_solver_type = n <= 200 ? ceres::DENSE_QR : ceres::SPARSE_NORMAL_CHOLESKY;
  if (!ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) &&
      !ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)) {
    solver.linear_solver_type = ceres::DENSE_QR;
  }
  solver.max_num_iterations = options.max_iterations;
  solver.logging_type = ceres::SILENT;
  ceres::Solver::Summary result;
  ceres::Solve(solver, &problem, &result);
  summary.iterations = static_cast<int>(result.iterations.size());
  summary.initial_cost = result.initial_cost;
  summary.final_cost = result.final_cost;
  summary.converged = result.termination_type == ceres::CONVERGENCE;
  if (!result.IsSolutionUsable()) return summary;  // the tree's poses stay
  for (size_t i = 0; i < n; ++i) {
    if (!used[i] || fixed[i]) continue;
    Sim3d& pose = (*world_from_node)[i];
    pose.scale = std::exp(nodes[i].log_scale[0]);
    pose.rotation = Eigen::Quaterniond(nodes[i].rotation[3], nodes[i].rotation[0], nodes[i].rotation[1],
                                       nodes[i].rotation[2]).normalized();
    pose.translation = Eigen::Map<const Eigen::Vector3d>(nodes[i].translation);
  }
  return summary;
}

}  // namespace g3ar
