// A chunk: a partition P_k of the proximity graph (its core images) grown by its
// highest-proximity outside neighbours into the expanded member set C_k (docs/chunking.md).
// Images shared by two chunks' members constrain their Sim(3) alignment.
#pragma once

#include <vector>

#include "g3ar/core/types.h"

namespace g3ar {

struct Chunk {
  chunk_t chunk_id = kInvalidChunkId;  // index in the chunk plan
  std::vector<image_t> core_images;  // P_k: disjoint across chunks
  std::vector<image_t> members;      // C_k, a superset of core_images, in inference order

  // Throws std::invalid_argument when members miss a core image or hold duplicates.
  void Check() const;
};

// Checks a set of chunks: unique ids, valid chunks, core images disjoint across chunks.
void CheckChunks(const std::vector<Chunk>& chunks);

}  // namespace g3ar
