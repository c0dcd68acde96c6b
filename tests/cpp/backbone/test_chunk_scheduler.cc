// The chunk scheduler: the largest chunks first, each to the first free device, several devices, retry and isolation of failing chunks.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <thread>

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
  // The chunks go out by decreasing image count {12, 11, 9, 7, 6, 5} (ids 0, 4, 2, 3, 5, 1), each to
  // the device that is free first: every device takes its chunks in that order, a retry stays on
  // its device, and the two devices together run each chunk (once, or twice when it failed).
  const std::vector<chunk_t> order = {0, 4, 2, 3, 5, 1};
  std::vector<chunk_t> both;
  for (const FakeBackbone* device : {&a, &b}) {
    std::vector<size_t> positions;
    for (chunk_t c : device->seen) positions.push_back(std::find(order.begin(), order.end(), c) - order.begin());
    REQUIRE(std::is_sorted(positions.begin(), positions.end()));
    both.insert(both.end(), device->seen.begin(), device->seen.end());
  }
  std::sort(both.begin(), both.end());
  REQUIRE(both == std::vector<chunk_t>{0, 1, 2, 2, 3, 4, 4, 5});
  for (const ChunkRunRecord& record : result.records) {
    const std::vector<chunk_t>& seen = record.device == 0 ? a.seen : b.seen;
    REQUIRE(std::count(seen.begin(), seen.end(), record.chunk_id) == record.attempts);
  }
  REQUIRE_THROWS_WITH(ChunkScheduler({}), Contains("at least one backbone"));
}

namespace {

// Calls `before` ahead of each prediction (to hold a device until another reaches a point).
class HookedBackbone : public FakeBackbone {
 public:
  HookedBackbone(std::string name, std::function<void(const Chunk&)> before)
      : FakeBackbone(std::move(name), {}), before_(std::move(before)) {}
  ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) override {
    before_(chunk);
    return FakeBackbone::Predict(images, chunk);
  }

 private:
  std::function<void(const Chunk&)> before_;
};

// Waits up to 20 s for `flag`; false if it never came.
bool WaitFor(const std::atomic<bool>& flag) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (!flag.load() && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  return flag.load();
}

}  // namespace

TEST_CASE("a device that is free takes the next chunk: no static split leaves it idle while another queues two") {
  // Image counts 10, 9, 8 on two devices. A split by counts gives device 0 {10} and device 1
  // {9, 8}; here device 1's first chunk lasts until the chunk of 8 is done, so that one must go
  // to device 0 once it is free (under the static split it waited behind device 1's first chunk
  // and both of device 1's chunks failed).
  const ImageCollection images = Images(27);
  std::vector<Chunk> chunks;
  image_t next = 0;
  for (size_t size : {10, 9, 8}) {
    Chunk c;
    c.chunk_id = static_cast<chunk_t>(chunks.size());
    for (size_t m = 0; m < size; ++m) c.core_images.push_back(next++);
    c.members = c.core_images;
    chunks.push_back(c);
  }
  std::atomic<bool> slow_started{false}, done{false};
  // The fast device starts once the slow one has taken its first chunk (so each takes one of the
  // first two); the slow one's chunks last until the last chunk is saved.
  HookedBackbone fast("fast", [&](const Chunk&) { WaitFor(slow_started); });
  HookedBackbone slow("slow", [&](const Chunk&) {
    slow_started = true;
    if (!WaitFor(done)) throw std::runtime_error("the other device never ran the last chunk");
  });
  const ChunkScheduler scheduler({&fast, &slow}, ChunkSchedulerOptions{/*max_attempts=*/1});
  const ChunkRunResult result = scheduler.Run(images, chunks, [&](const ChunkPrediction& prediction) {
    if (prediction.chunk_id == 2) done = true;
  });
  REQUIRE(result.failed.empty());
  // Which of the two first chunks each device starts with is a race; the last is the fast one's.
  REQUIRE(slow.seen.size() == 1);
  REQUIRE(fast.seen.size() == 2);
  REQUIRE(fast.seen.back() == 2);
  REQUIRE(result.records[2].device == 0);
  REQUIRE(result.records[slow.seen[0]].device == 1);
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
