// Typed identifiers shared by every stage. One id space per kind for the whole collection:
// an image keeps its image_t from the manifest through graph, chunks, predictions and exports.
#pragma once

#include <cstdint>
#include <limits>

namespace g3ar {

using image_t = uint32_t;     // index of an image in its ImageCollection
using camera_t = uint32_t;    // index of a camera (intrinsics group)
using sequence_t = uint32_t;  // index of a flight / sequence
using chunk_t = uint32_t;     // index of a chunk in a chunk plan

inline constexpr image_t kInvalidImageId = std::numeric_limits<image_t>::max();
inline constexpr camera_t kInvalidCameraId = std::numeric_limits<camera_t>::max();
inline constexpr sequence_t kInvalidSequenceId = std::numeric_limits<sequence_t>::max();
inline constexpr chunk_t kInvalidChunkId = std::numeric_limits<chunk_t>::max();

// One 64-bit key for an unordered pair of 32-bit ids (image or chunk): smaller id high.
inline constexpr uint64_t PairKey(uint32_t a, uint32_t b) {
  return a < b ? (uint64_t{a} << 32) | b : (uint64_t{b} << 32) | a;
}

}  // namespace g3ar
