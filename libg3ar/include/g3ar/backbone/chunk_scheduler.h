// Runs a backbone over chunks on several devices (docs/backbones.md: chunks are predicted on their own,
// in parallel, on any number of devices): one backbone instance per device, each on its own
// thread, taking the next chunk by decreasing image count as soon as it is free (longest
// processing time first, as in the paper's multi-GPU runs, with the real times deciding which
// device gets the next one). A chunk that throws is retried once on its device, then reported as
// failed; the run goes on and nothing else is lost.
#pragma once

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "g3ar/backbone/backbone.h"

namespace g3ar {

// LPT with estimated costs: items by decreasing cost, each to the currently least loaded of
// `bins` (ties: lowest index). Returns the item indices of each bin, in the order they were
// assigned. (ChunkScheduler applies the same rule with the real times.)
std::vector<std::vector<size_t>> AssignLongestProcessingTime(const std::vector<double>& costs, size_t bins);

struct ChunkSchedulerOptions {
  int max_attempts = 2;  // per chunk, on its device (2: one retry)
  void Check() const;
};

struct ChunkRunRecord {
  chunk_t chunk_id = kInvalidChunkId;
  size_t num_images = 0;
  size_t device = 0;
  int attempts = 0;
  double seconds = 0;          // of the last attempt
  bool succeeded = false;
  std::string error;           // of the last failed attempt
  size_t peak_rss_bytes = 0;   // the process's peak resident memory when the chunk finished
};

struct ChunkRunResult {
  std::vector<ChunkPrediction> predictions;  // of the chunks that succeeded, in chunk order
  std::vector<ChunkRunRecord> records;       // one per chunk, in chunk order
  std::vector<chunk_t> failed;
  std::vector<chunk_t> cancelled;            // not started because the run was cancelled
  double seconds = 0;
};

// How a run may be steered from outside.
struct ChunkRunControl {
  // When it becomes true, no further chunk starts (those running finish); the chunks not run
  // are listed in ChunkRunResult::cancelled. A Ctrl-C handler sets it.
  const std::atomic<bool>* cancel = nullptr;
  // false: predictions reach only on_prediction (streamed to disk), so a run over thousands of
  // images does not hold them all; ChunkRunResult::predictions stays empty.
  bool keep_predictions = true;
};

class ChunkScheduler {
 public:
  // One backbone per device; they must outlive the scheduler. Throws on an empty list or null.
  explicit ChunkScheduler(std::vector<Backbone*> devices, const ChunkSchedulerOptions& options = {});

  // `on_prediction` (optional) is called once per finished chunk, from the device's thread
  // (one call at a time), e.g. to save it as soon as it exists.
  ChunkRunResult Run(const ImageCollection& images, const std::vector<Chunk>& chunks,
                     const std::function<void(const ChunkPrediction&)>& on_prediction = {},
                     const ChunkRunControl& control = {}) const;

  size_t NumDevices() const { return devices_.size(); }

 private:
  std::vector<Backbone*> devices_;
  ChunkSchedulerOptions options_;
};

}  // namespace g3ar
