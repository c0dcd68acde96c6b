// LAS 1.4 point clouds (ASPRS LAS 1.4 R15): point data record format 7 (x y z as int32 counts of
// `scale` from a per-file offset, RGB, return 1 of 1, classification 1 "unclassified") and the
// CRS as an OGC WKT record (LASF_Projection 2112), which QGIS, CloudCompare, PDAL and laspy read.
// The offset is the cloud's minimum rounded down to a metre, so 1 mm steps cover 2,147 km.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace g3ar {

struct LasCloud {
  std::vector<Eigen::Vector3d> points;               // in the CRS (metres)
  std::vector<Eigen::Matrix<uint8_t, 3, 1>> colors;  // one per point, 8-bit (stored as 16-bit)
  std::string wkt;                                   // the CRS (empty: none recorded)
};

struct LasHeader {
  uint8_t version_major = 0, version_minor = 0;
  uint8_t point_format = 0;
  uint16_t global_encoding = 0;
  uint64_t num_points = 0;
  Eigen::Vector3d scale = Eigen::Vector3d::Zero(), offset = Eigen::Vector3d::Zero();
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();
  std::string generating_software;
};

// Throws std::invalid_argument for mismatched sizes, non-finite points, a non-positive scale, a
// WKT too long for a record or a cloud too wide for int32 counts of `scale`; std::runtime_error
// when the file cannot be written (atomically, core/atomic_file.h).
void WriteLas(const std::filesystem::path& path, const LasCloud& cloud, double scale = 0.001);

// Reads what WriteLas writes (LAS 1.4, point formats 6 and 7) and the WKT record; throws
// std::invalid_argument naming the problem for anything else or a damaged file.
LasCloud ReadLas(const std::filesystem::path& path, LasHeader* header = nullptr);

}  // namespace g3ar
