#include "g3ar/backbone/backbone.h"

#include "g3ar/core/error.h"

namespace g3ar {

void CheckPredictionForChunk(const ChunkPrediction& prediction, const Chunk& chunk) {
  const std::string who = prediction.backbone.empty() ? "backbone" : prediction.backbone;
  if (prediction.chunk_id != chunk.chunk_id) {
    G3AR_THROW_RUNTIME("{} returned chunk id {} for chunk {}", who, prediction.chunk_id,
                       chunk.chunk_id);
  }
  try {
    prediction.Check();
  } catch (const std::invalid_argument& error) {
    G3AR_THROW_RUNTIME("{} broke the prediction contract: {}", who, error.what());
  }
  if (prediction.images.size() != chunk.members.size()) {
    G3AR_THROW_RUNTIME("{} predicted {} images for chunk {} of {} members", who,
                       prediction.images.size(), chunk.chunk_id, chunk.members.size());
  }
  for (image_t member : chunk.members) {
    if (prediction.FindImage(member) == nullptr) {
      G3AR_THROW_RUNTIME("{} left out image {} of chunk {}", who, member, chunk.chunk_id);
    }
  }
}

}  // namespace g3ar
