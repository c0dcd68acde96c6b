#include "g3ar/features/tracks.h"

#include <algorithm>
#include <iterator>
#include <numeric>
#include <unordered_map>

#include "g3ar/core/error.h"
#include "g3ar/core/union_find.h"

namespace g3ar {
namespace {

uint64_t Key(image_t image_id, uint32_t keypoint) { return (static_cast<uint64_t>(image_id) << 32) | keypoint; }

}  // namespace

std::vector<std::vector<TrackElement>> BuildTracks(const std::vector<PairMatches>& pairs, size_t min_length,
                                                   TrackStats* stats, bool conflict_free) {
  G3AR_CHECK_ARG(min_length >= 2, "tracks need at least two images, min_length = {}", min_length);
  std::unordered_map<uint64_t, uint32_t> node_of;
  std::vector<TrackElement> elements;
  UnionFind sets;
  const auto node = [&](image_t image_id, uint32_t keypoint) {
    const auto [it, inserted] = node_of.emplace(Key(image_id, keypoint), 0);
    if (inserted) {
      it->second = sets.Add();
      elements.push_back({image_id, keypoint});
    }
    return it->second;
  };
  TrackStats local;
  if (!conflict_free) {
    for (const PairMatches& pair : pairs) {
      G3AR_CHECK_ARG(pair.image_id1 != pair.image_id2, "matches of image {} with itself", pair.image_id1);
      for (const auto& [k1, k2] : pair.matches) sets.Union(node(pair.image_id1, k1), node(pair.image_id2, k2));
    }
  } else {
    // Strongest pairs first (ties in the given order); the images of each set of two or more
    // nodes, sorted, keyed by the set's smallest node (UnionFind::Find).
    std::vector<size_t> pair_order(pairs.size());
    std::iota(pair_order.begin(), pair_order.end(), 0);
    std::stable_sort(pair_order.begin(), pair_order.end(),
                     [&](size_t a, size_t b) { return pairs[a].matches.size() > pairs[b].matches.size(); });
    std::unordered_map<uint32_t, std::vector<image_t>> images_of;
    for (size_t p : pair_order) {
      const PairMatches& pair = pairs[p];
      G3AR_CHECK_ARG(pair.image_id1 != pair.image_id2, "matches of image {} with itself", pair.image_id1);
      for (const auto& [k1, k2] : pair.matches) {
        const uint32_t a = node(pair.image_id1, k1), b = node(pair.image_id2, k2);
        const uint32_t set_a = sets.Find(a), set_b = sets.Find(b);
        if (set_a == set_b) continue;
        // A singleton's image is its element's; only sets of two or more nodes are stored.
        std::vector<image_t>& first = images_of.try_emplace(set_a, 1, elements[set_a].image_id).first->second;
        std::vector<image_t>& second = images_of.try_emplace(set_b, 1, elements[set_b].image_id).first->second;
        const std::vector<image_t>& small = first.size() <= second.size() ? first : second;
        const std::vector<image_t>& large = first.size() <= second.size() ? second : first;
        if (std::any_of(small.begin(), small.end(),
                        [&](image_t id) { return std::binary_search(large.begin(), large.end(), id); })) {
          ++local.conflicting_matches;
          if (first.size() == 1) images_of.erase(set_a);
          if (second.size() == 1) images_of.erase(set_b);
          continue;
        }
        std::vector<image_t> joined;
        joined.reserve(first.size() + second.size());
        std::merge(first.begin(), first.end(), second.begin(), second.end(), std::back_inserter(joined));
        sets.Union(a, b);
        images_of.erase(set_a);
        images_of.erase(set_b);
        images_of.emplace(std::min(set_a, set_b), std::move(joined));
      }
    }
  }

  // Group nodes by their set's smallest node id (UnionFind::Find), so groups come out in a fixed
  // order: that of their first observation.
  std::vector<uint32_t> group(elements.size());
  for (uint32_t n = 0; n < elements.size(); ++n) group[n] = sets.Find(n);
  std::vector<uint32_t> order(elements.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return group[a] < group[b]; });

  local.observations = elements.size();
  std::vector<std::vector<TrackElement>> tracks;
  for (size_t begin = 0; begin < order.size();) {
    size_t end = begin;
    while (end < order.size() && group[order[end]] == group[order[begin]]) ++end;
    std::vector<TrackElement> track;
    track.reserve(end - begin);
    for (size_t k = begin; k < end; ++k) track.push_back(elements[order[k]]);
    std::sort(track.begin(), track.end(), [](const TrackElement& a, const TrackElement& b) {
      return a.image_id != b.image_id ? a.image_id < b.image_id : a.keypoint < b.keypoint;
    });
    // Drop every image that appears more than once.
    std::vector<TrackElement> consistent;
    consistent.reserve(track.size());
    bool inconsistent = false;
    for (size_t k = 0; k < track.size();) {
      size_t same = k;
      while (same < track.size() && track[same].image_id == track[k].image_id) ++same;
      if (same - k == 1) {
        consistent.push_back(track[k]);
      } else {
        inconsistent = true;
        local.dropped_observations += same - k;
      }
      k = same;
    }
    local.inconsistent_tracks += inconsistent ? 1 : 0;
    if (consistent.size() >= min_length) tracks.push_back(std::move(consistent));
    begin = end;
  }
  local.tracks = tracks.size();
  if (stats != nullptr) *stats = local;
  return tracks;
}

}  // namespace g3ar
