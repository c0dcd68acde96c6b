// Binary little-endian PLY point clouds: x y z (float, or double for coordinates in a projected
// CRS, whose millions of metres a float holds only to half a metre), red green blue (uchar),
// optional confidence (float).
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>

namespace g3ar {

struct PointCloud {
  std::vector<Eigen::Vector3f> points;
  // When not empty (one per point), written as double x y z instead of `points`.
  std::vector<Eigen::Vector3d> precise_points;
  std::vector<Eigen::Matrix<uint8_t, 3, 1>> colors;  // one per point
  std::vector<float> confidence;                     // empty, or one per point
};

void WritePly(const std::filesystem::path& path, const PointCloud& cloud);
// Reads what WritePly writes (and any binary little-endian vertex-only PLY with those fields);
// double coordinates fill both precise_points and points.
PointCloud ReadPly(const std::filesystem::path& path);

}  // namespace g3ar
