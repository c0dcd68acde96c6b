// The abstract geometry backbone: predicts one chunk on its own, in its own frame.
// Implementations: neural (TorchScript, Python), simulated (synthetic scenes), classical SfM.
#pragma once

#include <string>

#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/chunking/chunk.h"
#include "g3ar/core/image_collection.h"

namespace g3ar {

class Backbone {
 public:
  virtual ~Backbone() = default;

  // A short name recorded in every prediction ("vggt", "pi3", "da3", "classical", ...).
  virtual std::string Name() const = 0;

  // Predicts every member of `chunk` (images of `images`). Throws on failure; the caller isolates
  // the chunk and reports it. The result must pass ChunkPrediction::Check() and list every member
  // (unregistered images marked, not dropped).
  virtual ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) = 0;
};

// Checks a backbone's output against the chunk it was asked for: same chunk id, every member
// present exactly once, contract satisfied. Throws std::runtime_error naming the backbone.
void CheckPredictionForChunk(const ChunkPrediction& prediction, const Chunk& chunk);

}  // namespace g3ar
