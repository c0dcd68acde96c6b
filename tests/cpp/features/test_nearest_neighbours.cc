// The nearest-neighbour searches behind descriptor matching (portable float, quantized AVX-512
// VNNI, AVX-512BW and AVX2) and guided matching under an epipolar constraint.
#include <algorithm>
#include <limits>
#include <random>

#include <catch2/catch.hpp>

#include "features/nearest_neighbours.h"
#include "g3ar/features/matcher.h"

using namespace g3ar;
using internal::NearestTwo;
using internal::NearestTwoImpl;
using Catch::Matchers::Contains;

namespace {

using Descriptors = internal::DescriptorMatrix;

// Non-negative unit rows, like (Root)SIFT.
Descriptors RandomPositiveRows(int n, int dim, std::mt19937_64& rng) {
  std::exponential_distribution<float> value(4.0f);
  Descriptors d(n, dim);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < dim; ++k) d(i, k) = value(rng);
    d.row(i).normalize();
  }
  return d;
}

// `second` holds a noisy copy of first[i] at row 3 i + 1 for every i (the others are distractors).
Descriptors PlantCopies(const Descriptors& first, int n2, std::mt19937_64& rng) {
  Descriptors second = RandomPositiveRows(n2, static_cast<int>(first.cols()), rng);
  std::normal_distribution<float> noise(0, 0.01f);
  for (int i = 0; i < first.rows(); ++i) {
    for (int k = 0; k < first.cols(); ++k) second(3 * i + 1, k) = std::max(0.0f, first(i, k) + noise(rng));
    second.row(3 * i + 1).normalize();
  }
  return second;
}

}  // namespace

TEST_CASE("each quantized kernel the CPU has agrees with the float search") {
  // VNNI (kQuantized where the CPU has it), AVX-512BW and AVX2: each forced where the CPU has it,
  // refused with a clear error where it does not.
  const NearestTwoImpl kernel =
      GENERATE(NearestTwoImpl::kQuantized, NearestTwoImpl::kQuantizedBw, NearestTwoImpl::kQuantizedAvx2);
  const bool available = kernel == NearestTwoImpl::kQuantizedAvx2 ? internal::CpuHasAvx2()
                         : kernel == NearestTwoImpl::kQuantizedBw ? internal::CpuHasAvx512Bw()
                                                                  : internal::CpuHasAvx512Bw() || internal::CpuHasAvx2();
  const char* name = kernel == NearestTwoImpl::kQuantizedAvx2 ? "AVX2"
                     : kernel == NearestTwoImpl::kQuantizedBw ? "AVX-512BW"
                     : internal::CpuHasVnni()                 ? "VNNI"
                     : internal::CpuHasAvx512Bw()             ? "AVX-512BW"
                                                              : "AVX2";
  INFO("kernel: " << name);
  if (!available) {
    WARN("the " << name << " kernel is not on this CPU: asking for it is an error");
    REQUIRE_THROWS_WITH(internal::FindNearestTwo(Descriptors::Ones(2, 8), Descriptors::Ones(2, 8), kernel),
                        Contains("AVX-512 (VNNI or BW) or AVX2"));
    return;
  }
  std::mt19937_64 rng(11);
  // Sizes that are not multiples of the kernel's blocks (4 rows, 16 columns, 4 bytes).
  const Descriptors first = RandomPositiveRows(203, 130, rng);
  const Descriptors second = PlantCopies(first, 617, rng);
  const NearestTwo portable = internal::FindNearestTwo(first, second, NearestTwoImpl::kPortable);
  const NearestTwo quantized = internal::FindNearestTwo(first, second, kernel);
  REQUIRE(quantized.best_j.size() == 203);
  REQUIRE(quantized.best_i.size() == 617);
  for (int i = 0; i < 203; ++i) {
    REQUIRE(portable.best_j[i] == 3 * i + 1);
    REQUIRE(quantized.best_j[i] == 3 * i + 1);
    REQUIRE(quantized.best[i] == Approx(portable.best[i]).margin(5e-3));
    REQUIRE(quantized.second[i] == Approx(portable.second[i]).margin(5e-3));
    REQUIRE(quantized.best_i[3 * i + 1] == i);
  }
  // Distractor columns: their best first descriptor agrees unless two are nearly tied.
  int agree = 0, distractors = 0;
  for (int j = 0; j < 617; ++j) {
    if (j % 3 == 1 && j / 3 < 203) continue;
    ++distractors;
    agree += quantized.best_i[j] == portable.best_i[j];
  }
  REQUIRE(agree >= 0.9 * distractors);
  // Same matches after the ratio and mutual tests.
  REQUIRE(MatchDescriptors(first, second, 0.8, true).size() == 203);
  // Negative descriptors are refused by the quantized search and handled by the portable one.
  Descriptors signed_first = first;
  signed_first(0, 0) = -0.1f;
  REQUIRE_THROWS_WITH(internal::FindNearestTwo(signed_first, second, kernel),
                      Contains("non-negative"));
  REQUIRE(internal::FindNearestTwo(signed_first, second).best_j[5] == 16);
  // So are NaN and infinite ones, in either image; -0 is zero and keeps the quantized search.
  Descriptors nan_first = first, infinite_second = second, negative_zero = first;
  nan_first(7, 129) = std::numeric_limits<float>::quiet_NaN();
  infinite_second(600, 64) = std::numeric_limits<float>::infinity();
  REQUIRE_THROWS_WITH(internal::FindNearestTwo(nan_first, second, kernel), Contains("finite"));
  REQUIRE_THROWS_WITH(internal::FindNearestTwo(first, infinite_second, kernel),
                      Contains("finite"));
  Descriptors zero = first;
  zero(3, 0) = 0.0f;
  negative_zero(3, 0) = -0.0f;
  const NearestTwo with_zero = internal::FindNearestTwo(zero, second, kernel);
  const NearestTwo with_negative_zero = internal::FindNearestTwo(negative_zero, second, kernel);
  REQUIRE(with_negative_zero.best_j == with_zero.best_j);
  REQUIRE(with_negative_zero.best == with_zero.best);
  REQUIRE(with_negative_zero.best_i == with_zero.best_i);
  // Rows at their maximum everywhere (every byte 127): the AVX-512BW kernel's byte-pair sums reach
  // 2 x 127 x 127 and must not saturate.
  const Descriptors flat = Descriptors(Descriptors::Ones(5, 128).rowwise().normalized());
  const NearestTwo top = internal::FindNearestTwo(flat, flat, kernel);
  for (int i = 0; i < 5; ++i) CHECK(top.best[i] == Approx(1.0f).margin(5e-3));
}

TEST_CASE("the bucketed epipolar search visits exactly the admissible pairs, for any line direction") {
  std::mt19937_64 rng(21);
  const Descriptors first = RandomPositiveRows(150, 64, rng), second = RandomPositiveRows(900, 64, rng);
  internal::KeypointMatrix x1(150, 2), x2(900, 2);
  std::uniform_real_distribution<float> u(0, 1600), v(0, 1200);
  for (int i = 0; i < 150; ++i) x1.row(i) << u(rng), v(rng);
  for (int j = 0; j < 900; ++j) x2.row(j) << u(rng), v(rng);
  // F of random camera pairs: lines of every slope, including near-vertical and near-horizontal.
  for (int trial = 0; trial < 6; ++trial) {
    Eigen::Matrix3d F = Eigen::Matrix3d::Random();
    if (trial == 0) F << 0, 0, 0, 0, 0, -1, 0, 1, 0;     // horizontal lines
    if (trial == 1) F << 0, 0, 1, 0, 0, 0, -1, 0, 0;     // vertical lines
    const internal::EpipolarGuide guide{F, trial < 2 ? 2.0 : 40.0, &x1, &x2};
    const NearestTwo bucketed = internal::FindNearestTwoGuided(first, second, guide);
    const NearestTwo exhaustive = internal::FindNearestTwoGuided(first, second, guide, true);
    CAPTURE(trial);
    REQUIRE(bucketed.best_j == exhaustive.best_j);
    REQUIRE(bucketed.best == exhaustive.best);
    REQUIRE(bucketed.second == exhaustive.second);
    REQUIRE(bucketed.best_i == exhaustive.best_i);
    REQUIRE(std::count(exhaustive.best_j.begin(), exhaustive.best_j.end(), -1) < 150);  // some admissible pairs
  }
}

TEST_CASE("guided matching finds matches a global ratio test rejects, and only on the epipolar line") {
  // Horizontal stereo: F = [e]_x with e = (1, 0, 0), so x2^T F x1 = y1 - y2 and the Sampson
  // distance is |y1 - y2| / sqrt(2).
  Eigen::Matrix3d F = Eigen::Matrix3d::Zero();
  F(1, 2) = -1;
  F(2, 1) = 1;
  REQUIRE(SampsonError(F, {10, 20}, {40, 23}) == Approx(3 / std::sqrt(2.0)));
  std::mt19937_64 rng(5);
  const int n = 40;
  ImageFeatures a, b;
  a.width = b.width = 640;
  a.height = b.height = 480;
  a.descriptors = RandomPositiveRows(n, 128, rng);
  b.descriptors = PlantCopies(a.descriptors, 3 * n, rng);
  a.keypoints.resize(n, 2);
  b.keypoints.resize(3 * n, 2);
  std::uniform_real_distribution<float> x(0, 640), y(0, 480);
  for (int j = 0; j < 3 * n; ++j) b.keypoints.row(j) << x(rng), y(rng);
  for (int i = 0; i < n; ++i) a.keypoints.row(i) << x(rng), b.keypoints(3 * i + 1, 1) + 0.5f;  // on the line
  // Repeated texture: first[0]'s twin far from its epipolar line makes it ambiguous globally.
  b.descriptors.row(0) = b.descriptors.row(1);
  b.keypoints(0, 1) = std::fmod(a.keypoints(0, 1) + 200.0f, 480.0f);
  // first[1]'s true partner is moved off the line: no admissible partner is left.
  b.keypoints(4, 1) = std::fmod(a.keypoints(1, 1) + 100.0f, 480.0f);
  const auto has_match_of = [](const std::vector<FeatureMatch>& matches, uint32_t i) {
    return std::any_of(matches.begin(), matches.end(), [&](const FeatureMatch& m) { return m.index1 == i; });
  };
  const std::vector<FeatureMatch> global = MatchDescriptors(a.descriptors, b.descriptors, 0.8, true);
  REQUIRE_FALSE(has_match_of(global, 0));
  const internal::EpipolarGuide guide{F, 2.0, &a.keypoints, &b.keypoints};
  const NearestTwo nearest = internal::FindNearestTwoGuided(a.descriptors, b.descriptors, guide);
  REQUIRE(nearest.best_j[0] == 1);
  for (int i = 2; i < n; ++i) REQUIRE(nearest.best_j[i] == 3 * i + 1);
  REQUIRE(nearest.best_j[1] != 4);
  const std::vector<FeatureMatch> guided = MatchDescriptorsGuided(a, b, {F, 2.0, {}, 0}, 0.8, true);
  REQUIRE(has_match_of(guided, 0));
  for (const FeatureMatch& m : guided) {
    REQUIRE(SampsonError(F, a.keypoints.row(m.index1).transpose().cast<double>(),
                         b.keypoints.row(m.index2).transpose().cast<double>()) <= 2.0);
    REQUIRE(m.index2 == 3 * m.index1 + 1);  // 1 = 3 * 0 + 1 as well
  }
  REQUIRE(guided.size() >= static_cast<size_t>(n - 2));
  REQUIRE_FALSE(has_match_of(guided, 1));
  // The interface's default keeps the matches of Match() that satisfy F.
  class Fixed : public Matcher {
   public:
    std::string Key() const override { return "fixed"; }
    ImageFeatures Extract(const std::filesystem::path&) const override { return {}; }
    std::vector<FeatureMatch> Match(const ImageFeatures&, const ImageFeatures&) const override {
      return {{2, 7, 0.1f}, {1, 4, 0.1f}, {3, 10, 0.1f}};
    }
  } fixed;
  const std::vector<FeatureMatch> filtered = fixed.MatchGuided(a, b, {F, 2.0, {}, 0});
  REQUIRE(filtered.size() == 2);
  REQUIRE(filtered[0].index1 == 2);
  REQUIRE(filtered[1].index1 == 3);
  // Bad guides are refused.
  REQUIRE_THROWS_WITH(MatchDescriptorsGuided(a, b, {Eigen::Matrix3d::Constant(NAN), 2.0, {}, 0}, 0.8, true),
                      Contains("finite F"));
}
