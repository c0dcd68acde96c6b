#include "g3ar/graph/proximity_graph.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

constexpr char kGraphMagic[] = "G3ARGRPH";
constexpr uint32_t kGraphVersion = 1;

}  // namespace

const char* EdgeKindName(EdgeKind kind) {
  switch (kind) {
    case EdgeKind::kTemporal:
      return "temporal";
    case EdgeKind::kRetrieval:
      return "retrieval";
    case EdgeKind::kPropagation:
      return "propagation";
    case EdgeKind::kReconnection:
      return "reconnection";
  }
  return "unknown";
}

EdgeKind EdgeKindFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array{EdgeKind::kTemporal, EdgeKind::kRetrieval, EdgeKind::kPropagation,
                                 EdgeKind::kReconnection},
                      &EdgeKindName, "edge kind");
}

void ProximityGraph::AddEdge(const ProximityEdge& edge) {
  const size_t n = NumImages();
  G3AR_CHECK_ARG(edge.image_id1 < n && edge.image_id2 < n,
                 "edge ({}, {}) refers to an image outside the graph's {} images", edge.image_id1,
                 edge.image_id2, n);
  G3AR_CHECK_ARG(edge.image_id1 != edge.image_id2, "edge links image {} to itself",
                 edge.image_id1);
  G3AR_CHECK_ARG(std::isfinite(edge.weight) && edge.weight >= 0,
                 "edge ({}, {}) has weight {}; weights must be finite and >= 0", edge.image_id1,
                 edge.image_id2, edge.weight);
  G3AR_CHECK_ARG(std::isfinite(edge.coverage) && edge.coverage >= 0 && edge.coverage <= 1,
                 "edge ({}, {}) has coverage {}, outside [0, 1]", edge.image_id1, edge.image_id2,
                 edge.coverage);
  G3AR_CHECK_ARG(static_cast<int>(edge.kind) < kNumEdgeKinds, "edge ({}, {}) has invalid kind {}",
                 edge.image_id1, edge.image_id2, static_cast<int>(edge.kind));
  const uint32_t index = static_cast<uint32_t>(edges_.size());
  G3AR_CHECK_ARG(edge_index_.emplace(PairKey(edge.image_id1, edge.image_id2), index).second,
                 "edge ({}, {}) is added twice", edge.image_id1, edge.image_id2);
  ProximityEdge stored = edge;
  if (stored.image_id1 > stored.image_id2) std::swap(stored.image_id1, stored.image_id2);
  edges_.push_back(stored);
  adjacency_[stored.image_id1].push_back(index);
  adjacency_[stored.image_id2].push_back(index);
}

const std::vector<uint32_t>& ProximityGraph::IncidentEdges(image_t image_id) const {
  G3AR_CHECK_ARG(image_id < NumImages(), "image id {} outside the graph's {} images", image_id,
                 NumImages());
  return adjacency_[image_id];
}

std::optional<size_t> ProximityGraph::FindEdge(image_t image_id1, image_t image_id2) const {
  const auto it = edge_index_.find(PairKey(image_id1, image_id2));
  if (it == edge_index_.end()) return std::nullopt;
  return it->second;
}

double ProximityGraph::Weight(image_t image_id1, image_t image_id2) const {
  const auto index = FindEdge(image_id1, image_id2);
  return index ? edges_[*index].weight : 0.0;
}

std::vector<size_t> ProximityGraph::CountByKind() const {
  std::vector<size_t> counts(kNumEdgeKinds, 0);
  for (const ProximityEdge& edge : edges_) ++counts[static_cast<int>(edge.kind)];
  return counts;
}

std::vector<std::vector<image_t>> ProximityGraph::Components() const {
  const size_t n = NumImages();
  std::vector<uint8_t> visited(n, 0);
  std::vector<std::vector<image_t>> components;
  std::vector<image_t> stack;
  for (image_t start = 0; start < n; ++start) {
    if (visited[start]) continue;
    std::vector<image_t> component;
    visited[start] = 1;
    stack.assign(1, start);
    while (!stack.empty()) {
      const image_t image = stack.back();
      stack.pop_back();
      component.push_back(image);
      for (uint32_t edge_index : adjacency_[image]) {
        const ProximityEdge& edge = edges_[edge_index];
        const image_t other = edge.image_id1 == image ? edge.image_id2 : edge.image_id1;
        if (!visited[other]) {
          visited[other] = 1;
          stack.push_back(other);
        }
      }
    }
    std::sort(component.begin(), component.end());
    components.push_back(std::move(component));
  }
  std::stable_sort(components.begin(), components.end(),
                   [](const auto& a, const auto& b) { return a.size() > b.size(); });
  return components;
}

std::vector<uint32_t> ProximityGraph::ComponentLabels() const {
  std::vector<uint32_t> labels(NumImages(), 0);
  const auto components = Components();
  for (uint32_t c = 0; c < components.size(); ++c) {
    for (image_t image : components[c]) labels[image] = c;
  }
  return labels;
}

void ProximityGraph::Save(const std::filesystem::path& path) const {
  BinaryWriter writer;
  writer.Write<uint64_t>(NumImages());
  writer.Write<uint64_t>(edges_.size());
  for (const ProximityEdge& edge : edges_) {
    writer.Write<uint32_t>(edge.image_id1);
    writer.Write<uint32_t>(edge.image_id2);
    writer.Write<uint8_t>(static_cast<uint8_t>(edge.kind));
    writer.Write<uint32_t>(edge.num_inliers);
    writer.Write<double>(edge.coverage);
    writer.Write<double>(edge.weight);
  }
  WriteBinaryFile(path, kGraphMagic, kGraphVersion, writer.buffer());
}

ProximityGraph ProximityGraph::Load(const std::filesystem::path& path) {
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kGraphMagic, kGraphVersion, &version);
  BinaryReader reader(payload, path.string());
  const uint64_t num_images = reader.Read<uint64_t>("num_images");
  G3AR_CHECK_ARG(num_images <= kMaxImages, "{}: impossible image count {} (g3ar reads at most {})", path.string(),
                 num_images, kMaxImages);
  ProximityGraph graph(num_images);
  const uint64_t num_edges = reader.ReadCount("edges", 29);
  for (uint64_t e = 0; e < num_edges; ++e) {
    ProximityEdge edge;
    edge.image_id1 = reader.Read<uint32_t>("edge.image_id1");
    edge.image_id2 = reader.Read<uint32_t>("edge.image_id2");
    edge.kind = static_cast<EdgeKind>(reader.Read<uint8_t>("edge.kind"));
    edge.num_inliers = reader.Read<uint32_t>("edge.num_inliers");
    edge.coverage = reader.Read<double>("edge.coverage");
    edge.weight = reader.Read<double>("edge.weight");
    try {
      graph.AddEdge(edge);
    } catch (const std::invalid_argument& error) {
      G3AR_THROW_ARG("{}: edge {} is invalid: {}", path.string(), e, error.what());
    }
  }
  reader.ExpectEnd();
  return graph;
}

}  // namespace g3ar
