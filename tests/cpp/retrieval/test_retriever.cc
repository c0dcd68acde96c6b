#include <cmath>
#include <fstream>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include <catch2/catch.hpp>

#include "g3ar/core/geodesy.h"
#include "g3ar/features/feature_store.h"
#include "g3ar/retrieval/retriever.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

using Descriptors = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// One image of a constructed collection: its flight, frame and position in a local ENU frame
// (metres; no GPS when empty).
struct Shot {
  sequence_t flight = 0;
  int frame = 0;
  std::optional<Eigen::Vector3d> enu;
  bool has_frame = true;
};

ImageCollection GpsCollection(const std::vector<Shot>& shots, std::vector<std::string> flights) {
  const EnuFrame frame(Eigen::Vector3d(47.0, 8.0, 400.0));
  std::vector<ImageInfo> infos;
  for (const Shot& shot : shots) {
    ImageInfo info;
    info.name = flights[shot.flight] + "/" + std::to_string(shot.frame);
    info.sequence_id = shot.flight;
    info.frame = shot.frame;
    info.has_frame = shot.has_frame;
    if (shot.enu) {
      const Eigen::Vector3d geo = frame.GeodeticFromEnu(*shot.enu);
      info.gps = GpsPosition{geo[0], geo[1], geo[2]};
    }
    infos.push_back(info);
  }
  return ImageCollection::FromImages(infos, std::move(flights));
}

std::vector<image_t> Ids(const std::vector<ScoredImage>& row) {
  std::vector<image_t> ids;
  for (const ScoredImage& s : row) ids.push_back(s.image_id);
  return ids;
}

// Extracts nothing: gives each image (by file name) the descriptors it was constructed with.
class TableMatcher : public Matcher {
 public:
  explicit TableMatcher(std::map<std::string, Descriptors> descriptors) : descriptors_(std::move(descriptors)) {}
  std::string Key() const override { return "table"; }
  ImageFeatures Extract(const fs::path& image_path) const override {
    ImageFeatures f;
    f.width = f.height = 100;
    const auto it = descriptors_.find(image_path.filename().string());
    if (it == descriptors_.end()) return f;
    f.descriptors = it->second;
    f.keypoints = Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor>::Zero(f.descriptors.rows(), 2);
    f.scales = Eigen::VectorXf::Ones(f.descriptors.rows());
    return f;
  }
  std::vector<FeatureMatch> Match(const ImageFeatures&, const ImageFeatures&) const override { return {}; }

 private:
  std::map<std::string, Descriptors> descriptors_;
};

// Images "0.jpg" ... of one flight, frames 0 ..., as (empty) files under ROOT/images.
ImageCollection FileCollection(const fs::path& root, int count) {
  const std::vector<ImageInfo> infos = testing::OneFlightImages(count);
  fs::create_directories(root / "images");
  for (const ImageInfo& info : infos) std::ofstream(root / "images" / info.name) << "x";
  return ImageCollection::FromImages(infos, {"f"}, root / "images");
}

}  // namespace

TEST_CASE("GPS retrieval returns nearest neighbours, excluding self and temporal neighbours") {
  const EnuFrame enu(Eigen::Vector3d(47.0, 8.0, 400.0));
  std::vector<ImageInfo> infos;
  for (int k = 0; k < 6; ++k) {
    ImageInfo info;
    info.name = std::to_string(k);
    info.sequence_id = 0;
    info.frame = k;
    const Eigen::Vector3d geo = enu.GeodeticFromEnu(Eigen::Vector3d(10.0 * k, 0, 0));
    info.gps = GpsPosition{geo[0], geo[1], geo[2]};
    infos.push_back(info);
  }
  const ImageCollection images = ImageCollection::FromImages(infos, {"f"});
  const auto lists = GpsRetriever().Retrieve(images, 2, 1);
  REQUIRE(lists[0].size() == 2);
  REQUIRE(lists[0][0].image_id == 2);  // 1 is a temporal neighbour
  REQUIRE(lists[0][1].image_id == 3);
  REQUIRE(lists[0][0].score == Approx(-20.0).margin(1e-3));
  GpsRetrieverOptions near;
  near.max_distance = 25;
  REQUIRE(GpsRetriever(near).Retrieve(images, 5, 1)[0].size() == 1);
}

TEST_CASE("VLAD scores are standardised per candidate flight, so other flights compete fairly") {
  std::vector<ImageInfo> infos;
  for (int k = 0; k < 8; ++k) {
    ImageInfo info;
    info.name = std::to_string(k);
    info.sequence_id = k < 4 ? 0 : 1;
    info.frame = k % 4;
    infos.push_back(info);
  }
  const ImageCollection images = ImageCollection::FromImages(infos, {"a", "b"});
  Eigen::MatrixXd similarity = Eigen::MatrixXd::Constant(8, 8, 0.3);
  similarity.row(0) << 1.0, 0.9, 0.8, 0.7, 0.5, 0.3, 0.3, 0.3;
  const Eigen::MatrixXd z = StandardizePerFlight(images, similarity, 0);
  // Flight a: mean 0.8, sd sqrt(0.02 / 3); flight b: mean 0.35, sd sqrt(0.0075).
  REQUIRE(std::isnan(z(0, 0)));
  REQUIRE(z(0, 1) == Approx(0.1 / std::sqrt(0.02 / 3)));
  REQUIRE(z(0, 3) == Approx(-0.1 / std::sqrt(0.02 / 3)));
  REQUIRE(z(0, 4) == Approx(0.15 / std::sqrt(0.0075)));
  REQUIRE(z(0, 5) == Approx(-0.05 / std::sqrt(0.0075)));
  // The other flight's best view now ranks first; on raw scores it is not even in the top 2.
  REQUIRE(TopKByScore(images, z, 2, 0)[0][0].image_id == 4);
  REQUIRE(TopKByScore(images, z, 2, 0)[0][1].image_id == 1);
  REQUIRE(TopKByScore(images, similarity, 2, 0)[0][0].image_id == 1);
  // Temporal exclusion leaves flight a with 2 candidates for image 0: too few, left out.
  const Eigen::MatrixXd windowed = StandardizePerFlight(images, similarity, 1);
  REQUIRE(std::isnan(windowed(0, 1)));
  REQUIRE(std::isnan(windowed(0, 2)));
  REQUIRE(std::isnan(windowed(0, 3)));
  REQUIRE(windowed(0, 4) == Approx(z(0, 4)));
  // A constant row: zero, not NaN.
  REQUIRE(StandardizePerFlight(images, Eigen::MatrixXd::Constant(8, 8, 0.5), 0)(1, 5) == 0.0);
}

TEST_CASE("GPS retrieval: exactly the nearest neighbours in order, by horizontal distance") {
  // Image 2 is 50 m higher: only its horizontal distance counts.
  const ImageCollection images = GpsCollection({{0, 0, Eigen::Vector3d(0, 0, 0)},
                                                {0, 1, Eigen::Vector3d(3, 0, 0)},
                                                {0, 2, Eigen::Vector3d(0, 5, 50)},
                                                {0, 3, Eigen::Vector3d(10, 10, 0)},
                                                {0, 4, Eigen::Vector3d(-7, 0, 0)}},
                                               {"f"});
  // k larger than the collection: every other image, nearest first.
  const auto lists = GpsRetriever().Retrieve(images, 10, 0);
  REQUIRE(lists.size() == 5);
  REQUIRE(Ids(lists[0]) == std::vector<image_t>{1, 2, 4, 3});
  REQUIRE(Ids(lists[1]) == std::vector<image_t>{0, 2, 4, 3});
  REQUIRE(Ids(lists[2]) == std::vector<image_t>{0, 1, 4, 3});
  REQUIRE(Ids(lists[3]) == std::vector<image_t>{2, 1, 0, 4});
  REQUIRE(Ids(lists[4]) == std::vector<image_t>{0, 2, 1, 3});
  REQUIRE(lists[0][0].score == Approx(-3.0).margin(1e-3));
  REQUIRE(lists[0][1].score == Approx(-5.0).margin(1e-3));
  REQUIRE(lists[0][3].score == Approx(-std::sqrt(200.0)).margin(1e-3));
  REQUIRE(lists[2][1].score == Approx(-std::sqrt(34.0)).margin(1e-3));
  REQUIRE(lists[3][3].score == Approx(-std::sqrt(389.0)).margin(1e-3));
  // k = 2 keeps the first two; k = 0 keeps none.
  const auto two = GpsRetriever().Retrieve(images, 2, 0);
  REQUIRE(Ids(two[3]) == std::vector<image_t>{2, 1});
  REQUIRE(Ids(two[4]) == std::vector<image_t>{0, 2});
  for (const auto& row : GpsRetriever().Retrieve(images, 0, 0)) REQUIRE(row.empty());
  // max_distance 6 m: image 3 is farther than that from everyone.
  GpsRetrieverOptions near;
  near.max_distance = 6;
  const auto within = GpsRetriever(near).Retrieve(images, 10, 0);
  REQUIRE(Ids(within[0]) == std::vector<image_t>{1, 2});
  REQUIRE(Ids(within[1]) == std::vector<image_t>{0, 2});
  REQUIRE(within[3].empty());
}

TEST_CASE("GPS retrieval: images without GPS get no neighbours and are no one's neighbour") {
  // Image 0 has no GPS, so the local frame starts at image 1.
  const ImageCollection images = GpsCollection({{0, 0, std::nullopt},
                                                {0, 1, Eigen::Vector3d(0, 0, 0)},
                                                {0, 2, Eigen::Vector3d(4, 0, 0)},
                                                {0, 3, Eigen::Vector3d(1, 0, 0)}},
                                               {"f"});
  const auto lists = GpsRetriever().Retrieve(images, 5, 0);
  REQUIRE(lists[0].empty());
  REQUIRE(Ids(lists[1]) == std::vector<image_t>{3, 2});
  REQUIRE(Ids(lists[2]) == std::vector<image_t>{3, 1});
  REQUIRE(Ids(lists[3]) == std::vector<image_t>{1, 2});
  REQUIRE(lists[2][0].score == Approx(-3.0).margin(1e-3));
  // No image with GPS: no error, every list empty.
  const ImageCollection blind = GpsCollection({{0, 0, std::nullopt}, {0, 1, std::nullopt}}, {"f"});
  std::vector<std::vector<ScoredImage>> none;
  REQUIRE_NOTHROW(none = GpsRetriever().Retrieve(blind, 5, 0));
  REQUIRE(none.size() == 2);
  REQUIRE(none[0].empty());
  REQUIRE(none[1].empty());
}

TEST_CASE("GPS retrieval: the temporal window excludes frames of the same flight, when they are ordered") {
  // Flight a (frames known) at x = 0, 1; flight b (frame order unknown) at x = 2, 3.5.
  const ImageCollection images = GpsCollection({{0, 0, Eigen::Vector3d(0, 0, 0)},
                                                {0, 1, Eigen::Vector3d(1, 0, 0)},
                                                {1, 0, Eigen::Vector3d(2, 0, 0), false},
                                                {1, 1, Eigen::Vector3d(3.5, 0, 0), false}},
                                               {"a", "b"});
  const auto lists = GpsRetriever().Retrieve(images, 3, 1);
  REQUIRE(Ids(lists[0]) == std::vector<image_t>{2, 3});  // 1 is its temporal neighbour
  REQUIRE(Ids(lists[1]) == std::vector<image_t>{2, 3});
  REQUIRE(Ids(lists[2]) == std::vector<image_t>{1, 3, 0});  // b's frames are not an order
  REQUIRE(Ids(lists[3]) == std::vector<image_t>{2, 1, 0});
}

TEST_CASE("VLAD: images whose descriptor sets are equal up to order retrieve each other first") {
  const fs::path root = testing::FreshTempDir("vlad_permuted");
  std::mt19937_64 rng(11);
  // Images 3, 4, 5 hold the descriptors of 0, 1, 2 in reverse order.
  std::map<std::string, Descriptors> table;
  for (int k = 0; k < 3; ++k) {
    const Descriptors d = testing::RandomUnitRows(30, 16, rng);
    table[std::to_string(k) + ".jpg"] = d;
    table[std::to_string(k + 3) + ".jpg"] = d.colwise().reverse();
  }
  REQUIRE((table["3.jpg"].row(0) == table["0.jpg"].row(29)));
  const TableMatcher matcher(table);
  const FeatureStore store(root / "features", matcher);
  const ImageCollection images = FileCollection(root, 6);
  VladOptions options;
  options.vocabulary_size = 8;
  options.descriptors_per_image = 30;
  options.kmeans_iterations = 10;
  const VladRetriever retriever(store, options);
  const auto lists = retriever.Retrieve(images, 10, 0);
  REQUIRE(lists.size() == 6);
  for (image_t i = 0; i < 6; ++i) {
    CAPTURE(i);
    REQUIRE(lists[i].size() == 5);  // k larger than the collection: every other image
    REQUIRE(lists[i][0].image_id == (i + 3) % 6);
    REQUIRE(lists[i][0].score == Approx(1.0).margin(1e-5));  // equal VLAD vectors
    REQUIRE(lists[i][1].score < 0.99);
    for (size_t r = 0; r < lists[i].size(); ++r) {
      REQUIRE(lists[i][r].image_id != i);
      if (r > 0) REQUIRE(lists[i][r].score <= lists[i][r - 1].score);
    }
  }
  // A temporal window of 3 frames hides image 0's twin (frame 3) from it.
  const auto windowed = retriever.Retrieve(images, 10, 3);
  REQUIRE(windowed[0].size() == 2);
  REQUIRE(std::set<image_t>{windowed[0][0].image_id, windowed[0][1].image_id} == std::set<image_t>{4, 5});
  REQUIRE(windowed[0][0].score < 0.99);
}

TEST_CASE("VLAD: a collection without features is refused") {
  const fs::path root = testing::FreshTempDir("vlad_empty");
  const TableMatcher matcher({});
  const FeatureStore store(root / "features", matcher);
  const ImageCollection images = FileCollection(root, 3);
  REQUIRE_THROWS_WITH(VladRetriever(store).Retrieve(images, 2, 0), Contains("no image has features"));
}

TEST_CASE("retriever options: Check() names the bad value, the retrievers check on construction") {
  REQUIRE_NOTHROW(GpsRetrieverOptions().Check());
  REQUIRE_NOTHROW(VladOptions().Check());
  GpsRetrieverOptions gps;
  gps.max_distance = -2.5;
  REQUIRE_THROWS_WITH(gps.Check(), Contains("max_distance must be >= 0, got -2.5"));
  REQUIRE_THROWS_AS(GpsRetriever(gps), std::invalid_argument);
  gps.max_distance = NAN;
  REQUIRE_THROWS_WITH(gps.Check(), Contains("got nan"));

  VladOptions vocabulary;
  vocabulary.vocabulary_size = 1;
  REQUIRE_THROWS_WITH(vocabulary.Check(), Contains("vocabulary_size must be >= 2, got 1"));
  VladOptions sample;
  sample.descriptors_per_image = 0;
  REQUIRE_THROWS_WITH(sample.Check(), Contains("descriptors_per_image must be >= 1, got 0"));
  VladOptions iterations;
  iterations.kmeans_iterations = -3;
  REQUIRE_THROWS_WITH(iterations.Check(), Contains("kmeans_iterations must be >= 1, got -3"));
  const fs::path root = testing::FreshTempDir("vlad_options");
  const TableMatcher matcher({});
  const FeatureStore store(root / "features", matcher);
  REQUIRE_THROWS_AS(VladRetriever(store, vocabulary), std::invalid_argument);
}

namespace {

// The dense reference the k-d tree replaces: every pair's horizontal distance, sorted.
std::vector<std::vector<ScoredImage>> DenseGpsNeighbours(const ImageCollection& images, int top_k, int window,
                                                         double max_distance) {
  const size_t n = images.NumImages();
  const std::vector<Eigen::Vector3d> enu = LocalEnuPositions(images);
  Eigen::MatrixXd similarity = Eigen::MatrixXd::Constant(n, n, NAN);
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = 0; j < n; ++j) {
      if (!enu[i].allFinite() || !enu[j].allFinite()) continue;
      const double distance = (enu[i] - enu[j]).head<2>().norm();
      if (max_distance <= 0 || distance <= max_distance) similarity(i, j) = -distance;
    }
  }
  return TopKByScore(images, similarity, top_k, window);
}

void RequireSameLists(const std::vector<std::vector<ScoredImage>>& got,
                      const std::vector<std::vector<ScoredImage>>& want) {
  REQUIRE(got.size() == want.size());
  for (size_t i = 0; i < got.size(); ++i) {
    INFO("image " << i);
    REQUIRE(Ids(got[i]) == Ids(want[i]));
    for (size_t r = 0; r < got[i].size(); ++r) REQUIRE(got[i][r].score == want[i][r].score);
  }
}

// The process's peak resident memory from now on (Linux: writing 5 to clear_refs resets VmHWM);
// false when the kernel refuses (the caller then bounds the growth of the old peak).
bool ResetPeakResident() {
  std::ofstream clear("/proc/self/clear_refs");
  clear << "5";
  clear.flush();
  return static_cast<bool>(clear);
}

// A field of /proc/self/status in bytes ("VmRSS", "VmHWM": now, the peak).
size_t StatusBytes(const std::string& field) {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind(field + ":", 0) == 0) return std::stoull(line.substr(field.size() + 1)) * 1024;
  }
  return 0;
}

}  // namespace

TEST_CASE("GPS retrieval (k-d tree): the dense search's lists, ties, windows and radius included") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> coordinate(-300, 300);
  std::vector<Shot> shots;
  // Two ordered flights on a 20 m grid (many equal distances: ties go to the smaller id), a third
  // flight of random positions without frame order, and a few images without GPS.
  for (int f = 0; f < 2; ++f) {
    for (int k = 0; k < 150; ++k) {
      shots.push_back({static_cast<sequence_t>(f), k, Eigen::Vector3d(20.0 * (k % 15), 20.0 * (k / 15) + f * 10, 0)});
    }
  }
  for (int k = 0; k < 200; ++k) {
    const bool located = k % 25 != 0;
    shots.push_back({2, k, located ? std::optional<Eigen::Vector3d>(Eigen::Vector3d(coordinate(rng), coordinate(rng), 5))
                                   : std::nullopt,
                     false});
  }
  const ImageCollection images = GpsCollection(shots, {"a", "b", "c"});
  for (const auto& [k, window, radius] : std::vector<std::tuple<int, int, double>>{
           {1, 0, 0}, {8, 0, 0}, {8, 3, 0}, {50, 2, 0}, {20, 1, 45.0}, {600, 0, 0}}) {
    INFO("k " << k << " window " << window << " radius " << radius);
    GpsRetrieverOptions options;
    options.max_distance = radius;
    RequireSameLists(GpsRetriever(options).Retrieve(images, k, window), DenseGpsNeighbours(images, k, window, radius));
  }
}

TEST_CASE("cosine top-k in row blocks: the dense lists, standardised per flight or not") {
  std::mt19937 rng(11);
  std::normal_distribution<float> gauss;
  std::vector<Shot> shots;
  for (int k = 0; k < 90; ++k) shots.push_back({static_cast<sequence_t>(k % 3), k / 3, std::nullopt});
  const ImageCollection images = GpsCollection(shots, {"a", "b", "c"});
  Eigen::MatrixXf descriptors(24, 90);
  for (Eigen::Index i = 0; i < descriptors.size(); ++i) descriptors.data()[i] = gauss(rng);
  descriptors.colwise().normalize();
  descriptors.col(17).setZero();  // an image without a descriptor
  const Eigen::MatrixXd dense = (descriptors.transpose() * descriptors).cast<double>();
  Eigen::MatrixXd masked = dense;
  masked.row(17).setConstant(NAN);
  masked.col(17).setConstant(NAN);
  for (int window : {0, 2}) {
    RequireSameLists(TopKByCosine(images, descriptors, 7, window, false), TopKByScore(images, masked, 7, window));
    RequireSameLists(TopKByCosine(images, descriptors, 7, window, true),
                     TopKByScore(images, StandardizePerFlight(images, masked, window), 7, window));
  }
  const auto lists = TopKByCosine(images, descriptors, 7, 0, true);
  REQUIRE(lists[17].empty());
  for (const auto& row : lists) {
    for (const ScoredImage& s : row) REQUIRE(s.image_id != 17);
  }
  REQUIRE_THROWS_AS(TopKByCosine(images, descriptors.leftCols(89), 7, 0, false), std::invalid_argument);
  descriptors(3, 4) = NAN;
  REQUIRE_THROWS_WITH(TopKByCosine(images, descriptors, 7, 0, false), Contains("NaN"));
}

#if defined(__has_feature)
#if __has_feature(address_sanitizer)
#define G3AR_TEST_UNDER_ASAN 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__)
#define G3AR_TEST_UNDER_ASAN 1
#endif

TEST_CASE("retrieval memory is O(N k): 20,000 images without an N x N matrix") {
  // 20,000 images in two flights: a dense similarity matrix would be 3.2 GB of doubles. Under
  // AddressSanitizer (its shadow memory and quarantine of freed blocks) the peak says nothing:
  // 2,000 images, lists checked only.
#ifdef G3AR_TEST_UNDER_ASAN
  constexpr int kImages = 2000;
  constexpr bool kMeasure = false;
#else
  constexpr int kImages = 20000;
  constexpr bool kMeasure = true;
#endif
  std::vector<Shot> shots;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> coordinate(0, 5000);
  for (int k = 0; k < kImages; ++k) {
    shots.push_back({static_cast<sequence_t>(k % 2), k / 2, Eigen::Vector3d(coordinate(rng), coordinate(rng), 0)});
  }
  const ImageCollection images = GpsCollection(shots, {"a", "b"});
  Eigen::MatrixXf descriptors(16, kImages);
  std::normal_distribution<float> gauss;
  for (Eigen::Index i = 0; i < descriptors.size(); ++i) descriptors.data()[i] = gauss(rng);
  descriptors.colwise().normalize();
  const bool reset = ResetPeakResident();
  const size_t before = StatusBytes(reset ? "VmRSS" : "VmHWM");
  const auto gps = GpsRetriever().Retrieve(images, 50, 3);
  const size_t after_gps = StatusBytes("VmHWM");
  const auto cosine = TopKByCosine(images, descriptors, 50, 3, true);
  const size_t grown = StatusBytes("VmHWM") - std::min(StatusBytes("VmHWM"), before);
  INFO("peak grew by " << grown / (1 << 20) << " MiB, " << (after_gps - std::min(after_gps, before)) / (1 << 20)
                       << " MiB after GPS (peak reset: " << reset << ")");
  // The lists (2 x 20,000 x 50 x 16 bytes = 32 MB) and a 32 MiB block, with room to spare; an
  // N x N matrix of doubles would add 3,200 MB.
  if (kMeasure) REQUIRE(grown < (size_t{400} << 20));
  REQUIRE(gps.size() == kImages);
  REQUIRE(cosine.size() == kImages);
  for (size_t i = 0; i < kImages; i += 97) {
    REQUIRE(gps[i].size() == 50);
    REQUIRE(cosine[i].size() == 50);
  }
}
