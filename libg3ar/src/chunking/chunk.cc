#include "g3ar/chunking/chunk.h"

#include <algorithm>
#include <unordered_map>
#include <unordered_set>

#include "g3ar/core/error.h"

namespace g3ar {

void Chunk::Check() const {
  G3AR_CHECK_ARG(chunk_id != kInvalidChunkId, "chunk has no id");
  G3AR_CHECK_ARG(!core_images.empty(), "chunk {} has no core images", chunk_id);
  std::unordered_set<image_t> member_set;
  for (image_t image : members) {
    G3AR_CHECK_ARG(member_set.insert(image).second, "chunk {} lists image {} twice", chunk_id,
                   image);
  }
  std::unordered_set<image_t> core_set;
  for (image_t image : core_images) {
    G3AR_CHECK_ARG(core_set.insert(image).second, "chunk {} lists core image {} twice", chunk_id,
                   image);
    G3AR_CHECK_ARG(member_set.count(image) > 0,
                   "chunk {}: core image {} is not among its members", chunk_id, image);
  }
}

void CheckChunks(const std::vector<Chunk>& chunks) {
  std::unordered_set<chunk_t> ids;
  std::unordered_map<image_t, chunk_t> core_owner;
  for (const Chunk& chunk : chunks) {
    chunk.Check();
    G3AR_CHECK_ARG(ids.insert(chunk.chunk_id).second, "chunk id {} is used twice",
                   chunk.chunk_id);
    for (image_t image : chunk.core_images) {
      const auto [it, inserted] = core_owner.emplace(image, chunk.chunk_id);
      G3AR_CHECK_ARG(inserted, "image {} is a core image of chunks {} and {}", image, it->second,
                     chunk.chunk_id);
    }
  }
}

}  // namespace g3ar
