#include "g3ar/chunking/rescue.h"

#include <algorithm>
#include <map>
#include <optional>
#include <utility>

#include "g3ar/core/error.h"
#include "g3ar/core/geodesy.h"

namespace g3ar {

namespace {

// The other end of `edge` from `id`.
image_t OtherEnd(const ProximityEdge& edge, image_t id) {
  return edge.image_id1 == id ? edge.image_id2 : edge.image_id1;
}

// Per image: up to `anchors_per_image` registered images to place it by, strongest first: its
// graph edges, then its sub-threshold pairs (graph.attempts), then the nearest by GPS. Empty for
// registered images and for those nothing could place.
std::vector<std::vector<image_t>> RankAnchors(const ImageCollection& images, const GraphBuildResult& graph,
                                              const std::vector<uint8_t>& registered, int anchors_per_image) {
  const size_t n = images.NumImages();
  std::vector<std::vector<image_t>> anchors(n);
  std::vector<std::vector<std::pair<double, image_t>>> weak(n);
  for (const PairAttempt& attempt : graph.attempts) {
    if (attempt.num_inliers == 0 || graph.graph.FindEdge(attempt.image_id1, attempt.image_id2).has_value()) continue;
    weak[attempt.image_id1].emplace_back(attempt.num_inliers, attempt.image_id2);
    weak[attempt.image_id2].emplace_back(attempt.num_inliers, attempt.image_id1);
  }
  std::optional<EnuFrame> enu;
  if (std::any_of(images.images().begin(), images.images().end(), [](const ImageInfo& i) { return i.gps.has_value(); })) {
    enu.emplace(EnuOriginOf(images));
  }
  const auto position = [&](image_t id) {
    const GpsPosition& gps = *images.Image(id).gps;
    return enu->EnuFromGeodetic({gps.latitude, gps.longitude, gps.altitude});
  };
  for (image_t id = 0; id < n; ++id) {
    if (registered[id]) continue;
    std::vector<std::pair<double, image_t>> ranked;
    for (uint32_t e : graph.graph.IncidentEdges(id)) {
      const ProximityEdge& edge = graph.graph.edges()[e];
      if (registered[OtherEnd(edge, id)]) ranked.emplace_back(edge.weight, OtherEnd(edge, id));
    }
    std::sort(ranked.rbegin(), ranked.rend());
    std::vector<std::pair<double, image_t>> sub = weak[id];
    std::sort(sub.rbegin(), sub.rend());
    for (const auto& [score, other] : sub) {
      if (registered[other]) ranked.emplace_back(score, other);
    }
    if (enu && images.Image(id).gps) {
      std::vector<std::pair<double, image_t>> near;
      for (image_t other = 0; other < n; ++other) {
        if (registered[other] && images.Image(other).gps) near.emplace_back((position(other) - position(id)).norm(), other);
      }
      std::sort(near.begin(), near.end());
      for (const auto& [distance, other] : near) ranked.emplace_back(-distance, other);
    }
    for (const auto& [score, other] : ranked) {
      if (static_cast<int>(anchors[id].size()) >= anchors_per_image) break;
      if (std::find(anchors[id].begin(), anchors[id].end(), other) == anchors[id].end()) anchors[id].push_back(other);
    }
  }
  return anchors;
}

// Groups of the unregistered images that have anchors: those that graph edges connect stay
// together. In order of their smallest image, members in search order.
std::vector<std::vector<image_t>> GroupLostImages(const GraphBuildResult& graph, const std::vector<uint8_t>& registered,
                                                  const std::vector<std::vector<image_t>>& anchors) {
  std::vector<int> group(registered.size(), -1);
  std::vector<std::vector<image_t>> groups;
  for (image_t seed = 0; seed < registered.size(); ++seed) {
    if (registered[seed] || anchors[seed].empty() || group[seed] >= 0) continue;
    group[seed] = static_cast<int>(groups.size());
    groups.push_back({seed});
    for (size_t head = 0; head < groups.back().size(); ++head) {
      const image_t id = groups.back()[head];
      for (uint32_t e : graph.graph.IncidentEdges(id)) {
        const image_t other = OtherEnd(graph.graph.edges()[e], id);
        if (!registered[other] && !anchors[other].empty() && group[other] < 0) {
          group[other] = group[seed];
          groups.back().push_back(other);
        }
      }
    }
  }
  return groups;
}

// A rescue chunk of `core`: the core first, then the anchors rank by rank, then up to `context`
// registered graph neighbours of the anchors (strongest edges first), within `chunk_budget`.
Chunk RescueChunk(chunk_t id, std::vector<image_t> core, const GraphBuildResult& graph,
                  const std::vector<uint8_t>& registered, const std::vector<std::vector<image_t>>& anchors,
                  int anchors_per_image, int chunk_budget, int context) {
  Chunk chunk;
  chunk.chunk_id = id;
  chunk.core_images = std::move(core);
  chunk.members = chunk.core_images;
  const auto absent = [&](image_t image) {
    return std::find(chunk.members.begin(), chunk.members.end(), image) == chunk.members.end();
  };
  for (size_t rank = 0; rank < static_cast<size_t>(anchors_per_image); ++rank) {
    for (image_t image : chunk.core_images) {
      if (rank < anchors[image].size() && static_cast<int>(chunk.members.size()) < chunk_budget &&
          absent(anchors[image][rank])) {
        chunk.members.push_back(anchors[image][rank]);
      }
    }
  }
  const size_t limit = std::min(static_cast<size_t>(chunk_budget), chunk.members.size() + context);
  std::vector<std::pair<double, image_t>> around;
  for (size_t k = chunk.core_images.size(); k < chunk.members.size(); ++k) {
    for (uint32_t e : graph.graph.IncidentEdges(chunk.members[k])) {
      const ProximityEdge& edge = graph.graph.edges()[e];
      const image_t other = OtherEnd(edge, chunk.members[k]);
      if (registered[other]) around.emplace_back(edge.weight, other);
    }
  }
  std::stable_sort(around.begin(), around.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  for (const auto& [weight, other] : around) {
    if (chunk.members.size() >= limit) break;
    if (absent(other)) chunk.members.push_back(other);
  }
  return chunk;
}

}  // namespace

std::vector<Chunk> PlanRescueChunks(const ImageCollection& images, const GraphBuildResult& graph,
                                    const std::vector<uint8_t>& registered, int anchors_per_image,
                                    int chunk_budget, chunk_t first_id, int context) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(registered.size() == n && graph.graph.NumImages() == n,
                 "rescue: {} registration flags and a graph of {} images for {} images", registered.size(),
                 graph.graph.NumImages(), n);
  G3AR_CHECK_ARG(anchors_per_image >= 1 && chunk_budget >= 2 && context >= 0,
                 "rescue: anchors_per_image {}, chunk_budget {} and context {}", anchors_per_image, chunk_budget,
                 context);
  const std::vector<std::vector<image_t>> anchors = RankAnchors(images, graph, registered, anchors_per_image);
  std::vector<Chunk> chunks;
  const size_t piece = static_cast<size_t>(std::max(1, chunk_budget / (1 + anchors_per_image)));
  for (std::vector<image_t>& members : GroupLostImages(graph, registered, anchors)) {
    std::sort(members.begin(), members.end());
    for (size_t begin = 0; begin < members.size(); begin += piece) {
      std::vector<image_t> core(members.begin() + begin, members.begin() + std::min(members.size(), begin + piece));
      chunks.push_back(RescueChunk(first_id + static_cast<chunk_t>(chunks.size()), std::move(core), graph, registered,
                                   anchors, anchors_per_image, chunk_budget, context));
    }
  }
  return chunks;
}

size_t UnregisterStrandedImages(const ChunkPlan& plan, int min_component, std::vector<uint8_t>* registered) {
  std::map<uint32_t, size_t> component_size;
  for (size_t k = 0; k < plan.chunks.size(); ++k) component_size[plan.stats[k].component] += plan.chunks[k].core_images.size();
  size_t largest = 0;
  for (const auto& [component, size] : component_size) largest = std::max(largest, size);
  const size_t min_size = static_cast<size_t>(min_component);
  size_t stranded = 0;
  for (size_t k = 0; k < plan.chunks.size(); ++k) {
    if (largest < min_size || component_size[plan.stats[k].component] >= min_size) continue;
    for (image_t image : plan.chunks[k].core_images) {
      stranded += (*registered)[image];
      (*registered)[image] = 0;
    }
  }
  return stranded;
}

}  // namespace g3ar
