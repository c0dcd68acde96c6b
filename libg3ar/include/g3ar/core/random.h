// A seeded random source (used by the synthetic generators and sampling) whose sequences are the same on every platform and standard library
// (std:: distributions are implementation-defined), so a synthetic scene is fully determined by
// its seed.
#pragma once

#include <cmath>
#include <cstdint>

#include <Eigen/Geometry>

namespace g3ar {

class SeededRandom {
 public:
  explicit SeededRandom(uint64_t seed) : state_(seed ^ 0x9E3779B97F4A7C15ull) { Next(); }

  // splitmix64.
  uint64_t Next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  double Uniform(double low, double high) { return low + (high - low) * Uniform(); }
  // Integer in [0, n).
  uint64_t Index(uint64_t n) { return n == 0 ? 0 : Next() % n; }
  // Standard normal (Box-Muller).
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u = 0;
    while (u <= 1e-300) u = Uniform();
    const double v = Uniform();
    const double radius = std::sqrt(-2.0 * std::log(u));
    spare_ = radius * std::sin(2.0 * M_PI * v);
    has_spare_ = true;
    return radius * std::cos(2.0 * M_PI * v);
  }
  // A generator for a sub-task, independent of this one's later draws.
  SeededRandom Fork(uint64_t salt) { return SeededRandom(Next() ^ (salt * 0xD1B54A32D192ED03ull)); }

 private:
  uint64_t state_;
  double spare_ = 0;
  bool has_spare_ = false;
};

// A rotation drawn uniformly from SO(3).
inline Eigen::Quaterniond RandomRotation(SeededRandom& rng) {
  const double w = rng.Normal(), x = rng.Normal(), y = rng.Normal(), z = rng.Normal();
  return Eigen::Quaterniond(w, x, y, z).normalized();
}

// A small rotation: random axis, angle ~ N(0, sigma_deg).
inline Eigen::Quaterniond SmallRotation(SeededRandom& rng, double sigma_deg) {
  const double x = rng.Normal(), y = rng.Normal(), z = rng.Normal();
  const double angle = sigma_deg * M_PI / 180.0 * rng.Normal();
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle, Eigen::Vector3d(x, y, z).normalized()));
}

}  // namespace g3ar
