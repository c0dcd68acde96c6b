// Helpers shared by the C++ tests.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <unistd.h>

#include <Eigen/Geometry>

#include "g3ar/core/image_collection.h"
#include "g3ar/core/sim3.h"

namespace g3ar::testing {

// Images "0.jpg" .. "<count - 1>.jpg" of one flight, frames in that order.
inline std::vector<ImageInfo> OneFlightImages(int count) {
  std::vector<ImageInfo> infos;
  for (int k = 0; k < count; ++k) {
    ImageInfo info;
    info.name = std::to_string(k) + ".jpg";
    info.sequence_id = 0;
    info.frame = k;
    infos.push_back(info);
  }
  return infos;
}

// The folders FreshTempDir made in this process: tests/cpp/temp_dirs.cc removes them when the
// run passes and keeps them, named, when it fails (a full ctest run writes ~3.5 GB of them).
inline std::vector<std::filesystem::path>& TempDirsOfThisRun() {
  static std::vector<std::filesystem::path> dirs;
  return dirs;
}

// A fresh, empty folder for one test (under $G3AR_TEST_TMP when ctest sets it).
inline std::filesystem::path FreshTempDir(const std::string& name) {
  const char* base = std::getenv("G3AR_TEST_TMP");
  const std::filesystem::path root =
      base != nullptr ? std::filesystem::path(base) : std::filesystem::temp_directory_path() / "g3ar_tests";
  const std::filesystem::path dir = root / (name + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  TempDirsOfThisRun().push_back(dir);
  return dir;
}

// Random vectors drawn in one order on every compiler. The tests' data (and the tolerances set on
// them) came from GCC, which evaluates the arguments of Eigen::Vector3d(d(rng), d(rng), d(rng))
// right to left; Clang evaluates them left to right, so the same seed gave other data and the
// sanitizer build (Clang) tested other cases. These draw in GCC's order: the last coordinate first.
template <typename Distribution, typename Rng>
Eigen::Vector3d Draw3(Distribution& d, Rng& rng) {
  const double z = d(rng), y = d(rng), x = d(rng);
  return Eigen::Vector3d(x, y, z);
}
template <typename Distribution, typename Rng>
Eigen::Vector2d Draw2(Distribution& d, Rng& rng) {
  const double y = d(rng), x = d(rng);
  return Eigen::Vector2d(x, y);
}

inline Eigen::Quaterniond RandomRotation(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  const double z = normal(rng), y = normal(rng), x = normal(rng), w = normal(rng);  // see Draw3
  return Eigen::Quaterniond(w, x, y, z).normalized();
}

inline Sim3d RandomSim3(std::mt19937_64& rng, double max_log_scale = 1.5, double translation = 10.0) {
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::normal_distribution<double> normal(0.0, translation);
  const Eigen::Vector3d t = Draw3(normal, rng);  // the arguments below in GCC's order (Draw3)
  const Eigen::Quaterniond q = RandomRotation(rng);
  const double scale = std::exp(max_log_scale * uniform(rng));
  return Sim3d(scale, q, t);
}

// n random unit-norm rows of size dim: descriptors (the layout of ImageFeatures::descriptors).
inline Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> RandomUnitRows(int n, int dim,
                                                                                           std::mt19937_64& rng) {
  std::normal_distribution<float> normal(0, 1);
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> d(n, dim);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < dim; ++k) d(i, k) = normal(rng);
    d.row(i).normalize();
  }
  return d;
}

inline double RotationErrorDeg(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  return a.angularDistance(b) * 180.0 / M_PI;
}

}  // namespace g3ar::testing
