// A static 3-D k-d tree for nearest-neighbour distances (Chamfer distances of large clouds).
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace g3ar {

class KdTree3 {
 public:
  using Points = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

  // Copies the points (non-finite points are rejected with std::invalid_argument).
  explicit KdTree3(const Points& points);

  size_t size() const { return order_.size(); }
  // Index (into the constructor's points) and squared distance of the nearest point.
  std::pair<uint32_t, double> Nearest(const Eigen::Vector3d& query) const;
  // Distances from each query to its nearest point, computed on num_threads threads.
  Eigen::VectorXd NearestDistances(const Points& queries, int num_threads = -1) const;

 private:
  void Build(uint32_t begin, uint32_t end, int depth);
  // `offsets` (per axis) and `cell_squared` (their squared sum): the query's distance to the cell
  // [begin, end) spans, so that a cell no nearer than the best point so far is skipped.
  void Search(uint32_t begin, uint32_t end, int depth, const Eigen::Vector3d& query, Eigen::Vector3d* offsets,
              double cell_squared, uint32_t* best, double* best_squared) const;

  Points points_;
  std::vector<uint32_t> order_;  // node at the middle of [begin, end) splits on depth % 3
};

}  // namespace g3ar
