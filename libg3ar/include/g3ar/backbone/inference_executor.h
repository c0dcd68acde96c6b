// Where chunk inference runs when it leaves this process (docs/distributed.md). Pipeline::Infer
// hands an InferenceExecutor the chunks that have no valid prediction yet, each with the path its
// prediction goes to (in the workspace, which every worker sees); the executor predicts them
// wherever it likes (g3ar.distributed.RayInferenceExecutor: Ray actors, one backbone each, each
// worker calling Pipeline::PredictChunkTo on its own Pipeline::Open of the workspace) and reports
// each chunk as ChunkScheduler does. Infer then records the predictions exactly as after a local
// run, so the merge, a resumed run and `g3ar infer --chunks` see no difference.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/chunk_scheduler.h"

namespace g3ar {

struct InferenceTask {
  Chunk chunk;
  std::filesystem::path path;  // where the chunk's prediction is to be saved (ChunkPrediction::Save)
};

// What became of one task.
struct InferenceOutcome {
  // chunk_id, num_images, device (the executor's worker), attempts (0: not started, the run was
  // cancelled), seconds, succeeded, error (of the last failed attempt), peak_rss_bytes (the worker's).
  ChunkRunRecord record;
  std::string backbone;             // the backbone's Name()
  std::string host;                 // the machine that predicted it
  std::vector<image_t> registered;  // the images the prediction registered
};

class InferenceExecutor {
 public:
  virtual ~InferenceExecutor() = default;
  // One outcome per task, in the tasks' order. A task that fails every attempt is reported
  // (succeeded false, its error), not thrown; throwing fails the whole call. `cancelled` (may
  // be empty) turns true on Ctrl-C: start no further task.
  virtual std::vector<InferenceOutcome> Predict(const std::string& workspace, const std::vector<InferenceTask>& tasks,
                                                const std::function<bool()>& cancelled) = 0;
};

}  // namespace g3ar
