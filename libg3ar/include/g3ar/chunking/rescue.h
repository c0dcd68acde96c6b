// Rescue chunks: once every planned chunk is predicted, the images no prediction registered
// (their chunk failed, or the backbone left them out) are predicted again together with
// registered neighbours, so that the merge can align them (BackboneStageOptions::rescue).
#pragma once

#include <cstdint>
#include <vector>

#include "g3ar/chunking/chunk.h"
#include "g3ar/chunking/chunker.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/graph/graph_builder.h"

namespace g3ar {

// Rescue chunks for the images no prediction registered (`registered[image]` is 0): the groups of
// such images that graph edges connect, each with up to `anchors_per_image` registered images per
// image (its strongest graph edges, then its strongest sub-threshold pairs in graph.attempts, then
// the nearest by GPS), members in that order (the group's images first), at most `chunk_budget`
// per chunk (bigger groups are split); ids from `first_id`. An image without any anchor is left
// out (nothing could place it). Cores are the group's images. Then up to `context` more members:
// registered graph neighbours of the anchors, strongest edges first (within the budget).
std::vector<Chunk> PlanRescueChunks(const ImageCollection& images, const GraphBuildResult& graph,
                                    const std::vector<uint8_t>& registered, int anchors_per_image,
                                    int chunk_budget, chunk_t first_id, int context = 0);

// Images of a proximity-graph component with fewer than `min_component` images are lost too,
// while a larger component exists: their own chunk places them in a frame of their own, aligned
// to nothing. Clears their flags in `registered` (per image) and returns how many were set.
size_t UnregisterStrandedImages(const ChunkPlan& plan, int min_component, std::vector<uint8_t>* registered);

}  // namespace g3ar
