#include "g3ar/backbone/chunk_scheduler.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <numeric>
#include <optional>
#include <thread>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"

namespace g3ar {
std::vector<std::vector<size_t>> AssignLongestProcessingTime(const std::vector<double>& costs, size_t bins) {
  G3AR_CHECK_ARG(bins >= 1, "LPT assignment needs at least one bin");
  std::vector<size_t> order(costs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return costs[a] > costs[b]; });
  std::vector<std::vector<size_t>> assignment(bins);
  std::vector<double> load(bins, 0.0);
  for (size_t item : order) {
    G3AR_CHECK_ARG(costs[item] >= 0 && std::isfinite(costs[item]), "LPT cost {} of item {} is not >= 0", costs[item],
                   item);
    const size_t bin = static_cast<size_t>(std::min_element(load.begin(), load.end()) - load.begin());
    assignment[bin].push_back(item);
    load[bin] += costs[item];
  }
  return assignment;
}

void ChunkSchedulerOptions::Check() const {
  G3AR_CHECK_ARG(max_attempts >= 1, "ChunkSchedulerOptions.max_attempts must be >= 1, got {}", max_attempts);
}

ChunkScheduler::ChunkScheduler(std::vector<Backbone*> devices, const ChunkSchedulerOptions& options)
    : devices_(std::move(devices)), options_(options) {
  options_.Check();
  G3AR_CHECK_ARG(!devices_.empty(), "ChunkScheduler needs at least one backbone (one per device)");
  for (const Backbone* backbone : devices_) G3AR_CHECK_ARG(backbone != nullptr, "ChunkScheduler: null backbone");
}

ChunkRunResult ChunkScheduler::Run(const ImageCollection& images, const std::vector<Chunk>& chunks,
                                   const std::function<void(const ChunkPrediction&)>& on_prediction,
                                   const ChunkRunControl& control) const {
  CheckChunks(chunks);
  const auto start = std::chrono::steady_clock::now();
  // LPT with the real times: chunks by decreasing image count, each taken by the first device
  // that is free (a static split by image counts left one worker idle while the other ran two).
  std::vector<size_t> queue(chunks.size());
  std::iota(queue.begin(), queue.end(), 0);
  std::stable_sort(queue.begin(), queue.end(),
                   [&](size_t a, size_t b) { return chunks[a].members.size() > chunks[b].members.size(); });
  std::atomic<size_t> next{0};
  ChunkRunResult result;
  result.records.resize(chunks.size());
  std::vector<std::optional<ChunkPrediction>> predictions(chunks.size());
  std::mutex callback_mutex;
  ProgressReporter progress("infer", chunks.size());
  const auto work = [&](size_t device) {
    Backbone& backbone = *devices_[device];
    for (size_t position = next++; position < queue.size(); position = next++) {
      const size_t index = queue[position];
      const Chunk& chunk = chunks[index];
      ChunkRunRecord& record = result.records[index];
      record.chunk_id = chunk.chunk_id;
      record.num_images = chunk.members.size();
      record.device = device;
      if (control.cancel != nullptr && control.cancel->load()) {
        record.error = "cancelled";
        continue;
      }
      for (int attempt = 1; attempt <= options_.max_attempts && !record.succeeded; ++attempt) {
        record.attempts = attempt;
        const auto chunk_start = std::chrono::steady_clock::now();
        try {
          ChunkPrediction prediction = backbone.Predict(images, chunk);
          CheckPredictionForChunk(prediction, chunk);
          if (on_prediction) {  // saving it: a chunk whose prediction could not be kept has not succeeded
            std::lock_guard<std::mutex> lock(callback_mutex);
            on_prediction(prediction);
          }
          record.succeeded = true;
          record.error.clear();
          if (control.keep_predictions) predictions[index] = std::move(prediction);
        } catch (const std::exception& e) {
          record.error = e.what();
          LogWarning("chunk {} on device {} ({}), attempt {} of {}: {}", chunk.chunk_id, device, backbone.Name(),
                     attempt, options_.max_attempts, e.what());
        }
        record.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - chunk_start).count();
      }
      record.peak_rss_bytes = PeakResidentBytes();
      progress.Advance();
    }
  };
  if (devices_.size() == 1) {
    work(0);
  } else {
    std::vector<std::thread> threads;
    for (size_t d = 0; d < devices_.size(); ++d) threads.emplace_back(work, d);
    for (std::thread& t : threads) t.join();
  }
  progress.Finish();
  for (size_t k = 0; k < chunks.size(); ++k) {
    if (predictions[k]) result.predictions.push_back(std::move(*predictions[k]));
    if (result.records[k].succeeded) continue;
    if (result.records[k].attempts == 0) {
      result.cancelled.push_back(chunks[k].chunk_id);
    } else {
      result.failed.push_back(chunks[k].chunk_id);
    }
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!result.failed.empty()) {
    LogWarning("{} of {} chunks failed after {} attempts each; the others are kept", result.failed.size(),
               chunks.size(), options_.max_attempts);
  }
  return result;
}

}  // namespace g3ar
