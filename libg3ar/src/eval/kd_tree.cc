#include "g3ar/eval/kd_tree.h"

#include <algorithm>
#include <limits>
#include <numeric>

#include "g3ar/core/error.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace {

constexpr uint32_t kLeafSize = 8;

}  // namespace

KdTree3::KdTree3(const Points& points) : points_(points), order_(points.rows()) {
  G3AR_CHECK_ARG(points.rows() > 0, "k-d tree needs at least one point");
  G3AR_CHECK_ARG(points.allFinite(), "k-d tree points must be finite");
  std::iota(order_.begin(), order_.end(), 0);
  Build(0, static_cast<uint32_t>(order_.size()), 0);
}

void KdTree3::Build(uint32_t begin, uint32_t end, int depth) {
  if (end - begin <= kLeafSize) return;
  const int axis = depth % 3;
  const uint32_t middle = begin + (end - begin) / 2;
  std::nth_element(order_.begin() + begin, order_.begin() + middle, order_.begin() + end,
                   [&](uint32_t a, uint32_t b) { return points_(a, axis) < points_(b, axis); });
  Build(begin, middle, depth + 1);
  Build(middle + 1, end, depth + 1);
}

// The far side of a split is searched only when its cell, not only its splitting plane, is nearer
// than the best point so far (incremental distance to the cell, as Arya and Mount's): for a query
// far from a compact cloud (a prediction collapsed to a patch, the ground truth's margin far
// from any estimate) every splitting plane lies nearer than the best point, and the plane test
// alone visits the whole tree for each query.
void KdTree3::Search(uint32_t begin, uint32_t end, int depth, const Eigen::Vector3d& query, Eigen::Vector3d* offsets,
                     double cell_squared, uint32_t* best, double* best_squared) const {
  if (end - begin <= kLeafSize) {
    for (uint32_t k = begin; k < end; ++k) {
      const double d = (points_.row(order_[k]).transpose() - query).squaredNorm();
      if (d < *best_squared) {
        *best_squared = d;
        *best = order_[k];
      }
    }
    return;
  }
  const int axis = depth % 3;
  const uint32_t middle = begin + (end - begin) / 2;
  const uint32_t node = order_[middle];
  const double node_squared = (points_.row(node).transpose() - query).squaredNorm();
  if (node_squared < *best_squared) {
    *best_squared = node_squared;
    *best = node;
  }
  const double offset = query[axis] - points_(node, axis);
  const bool left_first = offset < 0;
  const uint32_t near_begin = left_first ? begin : middle + 1, near_end = left_first ? middle : end;
  const uint32_t far_begin = left_first ? middle + 1 : begin, far_end = left_first ? end : middle;
  Search(near_begin, near_end, depth + 1, query, offsets, cell_squared, best, best_squared);
  const double old = (*offsets)[axis];
  const double far_squared = cell_squared - old * old + offset * offset;
  if (far_squared < *best_squared) {
    (*offsets)[axis] = offset;
    Search(far_begin, far_end, depth + 1, query, offsets, far_squared, best, best_squared);
    (*offsets)[axis] = old;
  }
}

std::pair<uint32_t, double> KdTree3::Nearest(const Eigen::Vector3d& query) const {
  uint32_t best = 0;
  double best_squared = std::numeric_limits<double>::infinity();
  Eigen::Vector3d offsets = Eigen::Vector3d::Zero();
  Search(0, static_cast<uint32_t>(order_.size()), 0, query, &offsets, 0.0, &best, &best_squared);
  return {best, best_squared};
}

Eigen::VectorXd KdTree3::NearestDistances(const Points& queries, int num_threads) const {
  G3AR_CHECK_ARG(queries.allFinite(), "k-d tree queries must be finite");
  Eigen::VectorXd distances(queries.rows());
  constexpr size_t kBlock = 4096;
  const size_t blocks = (static_cast<size_t>(queries.rows()) + kBlock - 1) / kBlock;
  ParallelFor(blocks, num_threads, [&](size_t block) {
    const Eigen::Index end = std::min<Eigen::Index>(queries.rows(), (block + 1) * kBlock);
    for (Eigen::Index i = block * kBlock; i < end; ++i) {
      distances[i] = std::sqrt(Nearest(queries.row(i).transpose()).second);
    }
  });
  return distances;
}

}  // namespace g3ar
