// The chunk scheduler: LPT assignment, several devices, retry and isolation of failing chunks.
#include <atomic>
#include <map>
#include <mutex>
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/backbone/chunk_scheduler.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

ImageCollection Images(int n) { return ImageCollection::FromImages(testing::OneFlightImages(n), {"f"}); }

// Marks every member unregistered (a valid, minimal prediction); throws on chosen chunks.
class FakeBackbone : public Backbone {
 public:
  FakeBackbone(std::string name, std::map<chunk_t, int> failures) : name_(std::move(name)), failures_(std::move(failures)) {}
  std::string Name() const override { return name_; }
  ChunkPrediction Predict(const ImageCollection&, const Chunk& chunk) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      seen.push_back(chunk.chunk_id);
      auto it = failures_.find(chunk.chunk_id);
      if (it != failures_.end() && it->second > 0) {
        --it->second;
        throw std::runtime_error("out of memory on chunk " + std::to_string(chunk.chunk_id));
      }
    }
    ChunkPrediction p;
    p.chunk_id = chunk.chunk_id;
    p.backbone = name_;
    p.height = p.width = 4;
    for (image_t i : chunk.members) {
      ImagePrediction image;
      image.image_id = i;
      image.registered = false;
      p.images.push_back(image);
    }
    return p;
  }
  std::vector<chunk_t> seen;

 private:
  std::string name_;
  std::map<chunk_t, int> failures_;
  std::mutex mutex_;
};

}  // namespace

TEST_CASE("longest processing time assigns by decreasing cost to the least loaded device") {
  const auto bins = AssignLongestProcessingTime({95, 40, 95, 60, 75, 30}, 3);
  // 95 -> 0, 95 -> 1, 75 -> 2, 60 -> 2 (75), 40 -> 0 (95 vs 95 vs 135: bin 0), 30 -> 1.
  REQUIRE(bins == std::vector<std::vector<size_t>>{{0, 1}, {2, 5}, {4, 3}});
  REQUIRE(AssignLongestProcessingTime({}, 2) == std::vector<std::vector<size_t>>(2));
  REQUIRE_THROWS_WITH(AssignLongestProcessingTime({1}, 0), Contains("at least one bin"));
  REQUIRE_THROWS_WITH(AssignLongestProcessingTime({-1}, 1), Contains("not >= 0"));
}

TEST_CASE("chunks run on several devices, a failing chunk is retried once, then reported, the rest kept") {
  const ImageCollection images = Images(40);
  std::vector<Chunk> chunks;
  const std::vector<size_t> sizes = {12, 5, 9, 7, 11, 6};
  image_t next = 0;
  for (size_t k = 0; k < sizes.size(); ++k) {
    Chunk c;
    c.chunk_id = static_cast<chunk_t>(k);
    for (size_t m = 0; m < sizes[k]; ++m) c.core_images.push_back(next++);
    c.members = c.core_images;
    chunks.push_back(c);
  }
  // Chunk 2 fails once (then succeeds on retry); chunk 4 always fails.
  FakeBackbone a("a", {{2, 1}, {4, 99}}), b("b", {{2, 1}, {4, 99}});
  const ChunkScheduler scheduler({&a, &b});
  std::atomic<int> callbacks{0};
  const ChunkRunResult result = scheduler.Run(images, chunks, [&](const ChunkPrediction&) { ++callbacks; });
  REQUIRE(result.failed == std::vector<chunk_t>{4});
  REQUIRE(result.predictions.size() == 5);
  REQUIRE(callbacks == 5);
  std::set<chunk_t> done;
  for (const ChunkPrediction& p : result.predictions) done.insert(p.chunk_id);
  REQUIRE(done == std::set<chunk_t>{0, 1, 2, 3, 5});
  REQUIRE(result.records.size() == 6);
  REQUIRE(result.records[2].attempts == 2);
  REQUIRE(result.records[2].succeeded);
  REQUIRE(result.records[4].attempts == 2);
  REQUIRE_FALSE(result.records[4].succeeded);
  REQUIRE_THAT(result.records[4].error, Contains("out of memory on chunk 4"));
  REQUIRE(result.records[0].attempts == 1);
  REQUIRE(result.records[0].peak_rss_bytes > 0);
  // LPT over image counts {12, 5, 9, 7, 11, 6}: device 0 gets 12, 7, 6 (ids 0, 3, 5); device 1
  // gets 11, 9, 5 (ids 4, 2, 1).
  for (chunk_t c : {0u, 3u, 5u}) REQUIRE(result.records[c].device == 0);
  for (chunk_t c : {4u, 2u, 1u}) REQUIRE(result.records[c].device == 1);
  REQUIRE(a.seen == std::vector<chunk_t>{0, 3, 5});
  REQUIRE(b.seen == std::vector<chunk_t>{4, 4, 2, 2, 1});
  REQUIRE_THROWS_WITH(ChunkScheduler({}), Contains("at least one backbone"));
}

TEST_CASE("a chunk whose prediction cannot be saved (disk full) is retried, then reported failed, never counted") {
  const ImageCollection images = Images(10);
  std::vector<Chunk> chunks(2);
  for (size_t k = 0; k < 2; ++k) {
    chunks[k].chunk_id = static_cast<chunk_t>(k);
    for (image_t i = 0; i < 5; ++i) chunks[k].core_images.push_back(static_cast<image_t>(5 * k + i));
    chunks[k].members = chunks[k].core_images;
  }
  FakeBackbone backbone("a", {});
  int saves = 0;
  const auto save = [&](const ChunkPrediction& prediction) {
    ++saves;
    if (prediction.chunk_id == 1) throw std::runtime_error("disk full: cannot write chunk_00001.g3p");
  };
  const ChunkRunResult result = ChunkScheduler({&backbone}).Run(images, chunks, save);
  REQUIRE(saves == 3);  // chunk 0 once, chunk 1 twice
  REQUIRE(result.failed == std::vector<chunk_t>{1});
  REQUIRE(result.records[0].succeeded);
  REQUIRE_FALSE(result.records[1].succeeded);
  REQUIRE(result.records[1].attempts == 2);
  REQUIRE_THAT(result.records[1].error, Contains("disk full"));
  REQUIRE(result.predictions.size() == 1);
  REQUIRE(result.predictions[0].chunk_id == 0);
}
