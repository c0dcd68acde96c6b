// Feature tracks: pairwise inlier matches joined into tracks, the connected components of
// (image, keypoint) observations (the classical backbone's over a chunk, the global refinement's
// over the whole reconstruction, refine/). A component that
// holds two keypoints of one image is inconsistent (some match in it is wrong): those images'
// observations are dropped from it, and the rest is kept when two or more images remain.
#pragma once

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "g3ar/core/types.h"

namespace g3ar {

struct PairMatches {
  image_t image_id1 = kInvalidImageId, image_id2 = kInvalidImageId;
  std::vector<std::pair<uint32_t, uint32_t>> matches;  // (keypoint in image 1, keypoint in image 2)
};

struct TrackElement {
  image_t image_id = kInvalidImageId;
  uint32_t keypoint = 0;
  bool operator==(const TrackElement& other) const {
    return image_id == other.image_id && keypoint == other.keypoint;
  }
};

struct TrackStats {
  size_t observations = 0;          // distinct (image, keypoint) pairs in any match
  size_t tracks = 0;                // kept
  size_t inconsistent_tracks = 0;   // components with two keypoints in one image
  size_t dropped_observations = 0;  // removed from inconsistent components
  size_t conflicting_matches = 0;   // not joined: they would put two keypoints of one image in a track
};

// Tracks with at least `min_length` images, each sorted by image id; the order of tracks is
// deterministic (by their smallest element). Plain union-find joins every match, and an image
// that a component then holds twice is dropped from it (`inconsistent_tracks`). With
// `conflict_free`, pairs are joined strongest first (most matches) and a match that would put
// a second keypoint of an image into a track is left out instead (`conflicting_matches`), so one
// wrong match no longer costs the whole component that image's observations: the synthetic
// small survey's graph lost 42% of its observations to inconsistent components.
std::vector<std::vector<TrackElement>> BuildTracks(const std::vector<PairMatches>& pairs, size_t min_length = 2,
                                                   TrackStats* stats = nullptr, bool conflict_free = false);

}  // namespace g3ar
