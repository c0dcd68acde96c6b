// The verified image-proximity graph G (docs/graph.md): undirected edges between images
// whose fundamental-matrix verification passed, weighted by w_ij = |M_ij| * max(rho_i, rho_j),
// each recording which candidate source proposed it. Built by graph/ (candidates + Verify), read
// by chunking/ (METIS weights) and merge/ (chunk-graph eta weights).
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "g3ar/core/types.h"

namespace g3ar {

enum class EdgeKind : uint8_t {
  kTemporal = 0,      // neighbours within +-k frames of one flight
  kRetrieval = 1,     // global-descriptor or GPS retrieval
  kPropagation = 2,   // i linked to the G0 neighbours of its retrieval match j
  kReconnection = 3,  // sub-threshold edge promoted to join two components
};
inline constexpr int kNumEdgeKinds = 4;

const char* EdgeKindName(EdgeKind kind);
EdgeKind EdgeKindFromName(const std::string& name);

struct ProximityEdge {
  image_t image_id1 = kInvalidImageId;  // always < image_id2 once in a graph
  image_t image_id2 = kInvalidImageId;  // the other image
  EdgeKind kind = EdgeKind::kTemporal;  // the candidate source that proposed the pair
  uint32_t num_inliers = 0;  // |M|: matches consistent with the pair's fundamental matrix
  double coverage = 0;  // max(rho_i, rho_j), in [0, 1]
  double weight = 0;    // w_ij
};

class ProximityGraph {
 public:
  explicit ProximityGraph(size_t num_images = 0) : adjacency_(num_images) {}

  // Adds an undirected edge (endpoints in either order). Throws on out-of-range or equal
  // endpoints, a non-finite or negative weight, or an edge that already exists.
  void AddEdge(const ProximityEdge& edge);

  size_t NumImages() const { return adjacency_.size(); }
  size_t NumEdges() const { return edges_.size(); }
  const std::vector<ProximityEdge>& edges() const { return edges_; }
  // Indices into edges() of the edges at an image.
  const std::vector<uint32_t>& IncidentEdges(image_t image_id) const;
  std::optional<size_t> FindEdge(image_t image_id1, image_t image_id2) const;
  // w_ij, or 0 when the images are not linked.
  double Weight(image_t image_id1, image_t image_id2) const;
  // Edge counts indexed by EdgeKind.
  std::vector<size_t> CountByKind() const;

  // Connected components, largest first (ties by smallest image id); isolated images form
  // components of their own.
  std::vector<std::vector<image_t>> Components() const;
  // Component index (into Components()) of each image.
  std::vector<uint32_t> ComponentLabels() const;

  void Save(const std::filesystem::path& path) const;
  static ProximityGraph Load(const std::filesystem::path& path);

 private:
  std::vector<ProximityEdge> edges_;
  std::vector<std::vector<uint32_t>> adjacency_;
  std::unordered_map<uint64_t, uint32_t> edge_index_;
};

}  // namespace g3ar
