#include "g3ar/chunking/chunker.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <queue>
#include <unordered_map>

#include <metis.h>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"

namespace g3ar {
namespace {

constexpr char kPlanMagic[] = "G3ARPLAN";
constexpr uint32_t kPlanVersion = 1;

struct Partition {
  std::vector<image_t> images;
  PartitionMethod method;
};

std::vector<Partition> SequentialSplit(const std::vector<image_t>& images, int budget) {
  std::vector<Partition> parts;
  const size_t count = (images.size() + budget - 1) / budget;
  // Equal sizes rather than full chunks and a remainder.
  for (size_t k = 0; k < count; ++k) {
    const size_t begin = k * images.size() / count, end = (k + 1) * images.size() / count;
    parts.push_back({std::vector<image_t>(images.begin() + begin, images.begin() + end),
                     PartitionMethod::kSequential});
  }
  return parts;
}

// METIS k-way on the subgraph induced by `images`; parts above the budget are split again.
std::vector<Partition> MetisSplit(const ProximityGraph& graph, const std::vector<image_t>& images,
                                  int budget, int seed, int depth = 0) {
  if (static_cast<int>(images.size()) <= budget) return {{images, PartitionMethod::kMetis}};
  std::unordered_map<image_t, idx_t> local;
  for (size_t k = 0; k < images.size(); ++k) local.emplace(images[k], static_cast<idx_t>(k));
  std::vector<idx_t> xadj(1, 0), adjncy, adjwgt;
  bool any_weight = false;
  for (image_t image : images) {
    for (uint32_t e : graph.IncidentEdges(image)) {
      const ProximityEdge& edge = graph.edges()[e];
      const image_t other = edge.image_id1 == image ? edge.image_id2 : edge.image_id1;
      const auto it = local.find(other);
      if (it == local.end()) continue;
      adjncy.push_back(it->second);
      const idx_t weight = static_cast<idx_t>(std::clamp(std::lround(edge.weight), 0L, 1L << 24));
      any_weight |= weight > 0;
      adjwgt.push_back(std::max<idx_t>(weight, 1));
    }
    xadj.push_back(static_cast<idx_t>(adjncy.size()));
  }
  if (!any_weight || depth > 8) return SequentialSplit(images, budget);
  idx_t vertices = static_cast<idx_t>(images.size()), constraints = 1;
  idx_t parts = static_cast<idx_t>((images.size() + budget - 1) / budget);
  idx_t options[METIS_NOPTIONS];
  METIS_SetDefaultOptions(options);
  options[METIS_OPTION_SEED] = seed;
  options[METIS_OPTION_NUMBERING] = 0;
  idx_t objective = 0;
  std::vector<idx_t> part(images.size(), 0);
  const int status = METIS_PartGraphKway(&vertices, &constraints, xadj.data(), adjncy.data(), nullptr,
                                         nullptr, adjwgt.data(), &parts, nullptr, nullptr, options,
                                         &objective, part.data());
  if (status != METIS_OK) {
    LogWarning("METIS failed ({}) on a component of {} images; splitting it sequentially", status,
               images.size());
    return SequentialSplit(images, budget);
  }
  std::vector<std::vector<image_t>> groups(parts);
  for (size_t k = 0; k < images.size(); ++k) groups[part[k]].push_back(images[k]);
  std::vector<Partition> out;
  for (std::vector<image_t>& group : groups) {
    if (group.empty()) continue;
    for (Partition& p : MetisSplit(graph, group, budget, seed, depth + 1)) out.push_back(std::move(p));
  }
  return out;
}

}  // namespace

const char* PartitionMethodName(PartitionMethod method) {
  switch (method) {
    case PartitionMethod::kWholeComponent:
      return "whole_component";
    case PartitionMethod::kMetis:
      return "metis";
    case PartitionMethod::kSequential:
      return "sequential";
  }
  return "unknown";
}

void ChunkerOptions::Check() const {
  G3AR_CHECK_ARG(partition_budget >= 1, "ChunkerOptions.partition_budget must be >= 1, got {}",
                 partition_budget);
  G3AR_CHECK_ARG(chunk_budget >= partition_budget,
                 "ChunkerOptions.chunk_budget ({}) must be >= partition_budget ({})", chunk_budget,
                 partition_budget);
}

void SequentialChunkerOptions::Check() const {
  G3AR_CHECK_ARG(chunk_size >= 2 && overlap >= 0 && overlap < chunk_size,
                 "sequential chunks need chunk_size >= 2 and 0 <= overlap < chunk_size, got {} / {}",
                 chunk_size, overlap);
}

void ChunkPlan::Check() const {
  G3AR_CHECK_ARG(stats.size() == chunks.size(), "chunk plan: {} chunks but {} stats", chunks.size(),
                 stats.size());
  CheckChunks(chunks);
  // Every image is some chunk's core image (checked below): a plan claiming more images than its
  // chunks hold is refused before the coverage array is sized by the claim (a damaged count).
  size_t core_images = 0;
  for (const Chunk& chunk : chunks) core_images += chunk.core_images.size();
  G3AR_CHECK_ARG(num_images <= core_images, "chunk plan: {} of {} images are in no chunk's core", num_images - core_images,
                 num_images);
  std::vector<uint8_t> covered(num_images, 0);
  for (size_t k = 0; k < chunks.size(); ++k) {
    G3AR_CHECK_ARG(chunks[k].chunk_id == k, "chunk plan: chunk at position {} has id {}", k,
                   chunks[k].chunk_id);
    for (image_t image : chunks[k].members) {
      G3AR_CHECK_ARG(image < num_images, "chunk plan: chunk {} holds image {} of {}", k, image,
                     num_images);
    }
    for (image_t image : chunks[k].core_images) covered[image] = 1;
  }
  const size_t missing = std::count(covered.begin(), covered.end(), 0);
  G3AR_CHECK_ARG(missing == 0, "chunk plan: {} of {} images are in no chunk's core", missing,
                 num_images);
}

void ChunkPlan::Save(const std::filesystem::path& path) const {
  Check();
  BinaryWriter writer;
  writer.Write<uint64_t>(num_images);
  writer.Write<uint64_t>(chunks.size());
  for (size_t k = 0; k < chunks.size(); ++k) {
    writer.WriteVector(chunks[k].core_images);
    writer.WriteVector(chunks[k].members);
    const ChunkStats& s = stats[k];
    writer.Write<uint32_t>(s.component);
    writer.Write<uint8_t>(static_cast<uint8_t>(s.method));
    writer.Write<double>(s.internal_weight);
    writer.Write<double>(s.cut_weight);
    writer.Write<uint64_t>(s.expanded);
  }
  WriteBinaryFile(path, kPlanMagic, kPlanVersion, writer.buffer());
}

ChunkPlan ChunkPlan::Load(const std::filesystem::path& path) {
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kPlanMagic, kPlanVersion, &version);
  BinaryReader reader(payload, path.string());
  ChunkPlan plan;
  plan.num_images = reader.Read<uint64_t>("num_images");
  const uint64_t count = reader.ReadCount("chunks", 16);
  for (uint64_t k = 0; k < count; ++k) {
    Chunk chunk;
    chunk.chunk_id = static_cast<chunk_t>(k);
    chunk.core_images = reader.ReadVector<image_t>("core_images");
    chunk.members = reader.ReadVector<image_t>("members");
    ChunkStats s;
    s.component = reader.Read<uint32_t>("component");
    const uint8_t method = reader.Read<uint8_t>("method");
    G3AR_CHECK_ARG(method <= 2, "{}: chunk {} has invalid partition method {}", path.string(), k, method);
    s.method = static_cast<PartitionMethod>(method);
    s.internal_weight = reader.Read<double>("internal_weight");
    s.cut_weight = reader.Read<double>("cut_weight");
    s.expanded = reader.Read<uint64_t>("expanded");
    plan.chunks.push_back(std::move(chunk));
    plan.stats.push_back(s);
  }
  reader.ExpectEnd();
  try {
    plan.Check();
  } catch (const std::invalid_argument& error) {
    G3AR_THROW_ARG("{}: file parses but is not a valid plan: {}", path.string(), error.what());
  }
  return plan;
}

Chunker::Chunker(const ChunkerOptions& options) : options_(options) { options_.Check(); }

ChunkPlan Chunker::Plan(const ProximityGraph& graph) const {
  ChunkPlan plan;
  plan.num_images = graph.NumImages();
  const std::vector<std::vector<image_t>> components = graph.Components();
  std::vector<int> chunk_of(graph.NumImages(), -1);
  for (uint32_t c = 0; c < components.size(); ++c) {
    const std::vector<image_t>& images = components[c];
    std::vector<Partition> parts;
    if (static_cast<int>(images.size()) <= options_.partition_budget) {
      parts.push_back({images, PartitionMethod::kWholeComponent});
    } else {
      parts = MetisSplit(graph, images, options_.partition_budget, options_.metis_seed);
    }
    for (Partition& part : parts) {
      Chunk chunk;
      chunk.chunk_id = static_cast<chunk_t>(plan.chunks.size());
      std::sort(part.images.begin(), part.images.end());
      chunk.core_images = std::move(part.images);
      for (image_t image : chunk.core_images) chunk_of[image] = static_cast<int>(chunk.chunk_id);
      ChunkStats stats;
      stats.component = c;
      stats.method = part.method;
      plan.chunks.push_back(std::move(chunk));
      plan.stats.push_back(stats);
    }
  }
  // Weights inside and across cores.
  for (const ProximityEdge& edge : graph.edges()) {
    const int a = chunk_of[edge.image_id1], b = chunk_of[edge.image_id2];
    if (a == b) {
      plan.stats[a].internal_weight += edge.weight;
    } else {
      plan.stats[a].cut_weight += edge.weight;
      plan.stats[b].cut_weight += edge.weight;
    }
  }
  // Expansion by the highest-proximity outside neighbours.
  for (size_t k = 0; k < plan.chunks.size(); ++k) {
    Chunk& chunk = plan.chunks[k];
    std::unordered_map<image_t, double> best;
    for (image_t image : chunk.core_images) {
      for (uint32_t e : graph.IncidentEdges(image)) {
        const ProximityEdge& edge = graph.edges()[e];
        const image_t other = edge.image_id1 == image ? edge.image_id2 : edge.image_id1;
        if (chunk_of[other] == static_cast<int>(k)) continue;
        double& score = best[other];
        score = std::max(score, edge.weight);
      }
    }
    std::vector<std::pair<double, image_t>> candidates;
    for (const auto& [image, score] : best) candidates.emplace_back(score, image);
    std::sort(candidates.begin(), candidates.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    chunk.members = chunk.core_images;
    for (const auto& [score, image] : candidates) {
      if (chunk.members.size() >= static_cast<size_t>(options_.chunk_budget)) break;
      chunk.members.push_back(image);
      ++plan.stats[k].expanded;
    }
  }
  plan.Check();
  return plan;
}

ChunkPlan SequentialChunks(size_t num_images, const SequentialChunkerOptions& options) {
  std::vector<image_t> order(num_images);
  std::iota(order.begin(), order.end(), 0);
  return SequentialChunks(order, options);
}

ChunkPlan SequentialChunks(const std::vector<image_t>& order, const SequentialChunkerOptions& options) {
  options.Check();
  const size_t num_images = order.size();
  G3AR_CHECK_ARG(num_images > 0, "sequential chunks of an empty collection");
  {
    std::vector<uint8_t> seen(num_images, 0);
    for (image_t image : order) {
      G3AR_CHECK_ARG(image < num_images && !seen[image], "sequential chunks: the order is not a permutation of "
                                                         "0..{} (image {})", num_images - 1, image);
      seen[image] = 1;
    }
  }
  ChunkPlan plan;
  plan.num_images = num_images;
  const size_t step = static_cast<size_t>(options.chunk_size - options.overlap);
  for (size_t start = 0; start < num_images; start += step) {
    Chunk chunk;
    chunk.chunk_id = static_cast<chunk_t>(plan.chunks.size());
    const bool last = start + options.chunk_size >= num_images;
    const size_t core_end = last ? num_images : start + step;
    const size_t member_end = std::min(num_images, start + options.chunk_size);
    for (size_t i = start; i < core_end; ++i) chunk.core_images.push_back(order[i]);
    for (size_t i = start; i < member_end; ++i) chunk.members.push_back(order[i]);
    ChunkStats stats;
    stats.method = PartitionMethod::kSequential;
    stats.expanded = chunk.members.size() - chunk.core_images.size();
    plan.chunks.push_back(std::move(chunk));
    plan.stats.push_back(stats);
    if (last) break;
  }
  plan.Check();
  return plan;
}

std::vector<image_t> SimilarityOrder(const std::vector<std::vector<ScoredImage>>& neighbours) {
  const size_t n = neighbours.size();
  G3AR_CHECK_ARG(n > 0, "similarity order of an empty collection");
  // Symmetric lists, best first (score, then lower id); a pair listed both ways keeps its best.
  std::vector<std::unordered_map<image_t, double>> links(n);
  for (size_t i = 0; i < n; ++i) {
    for (const ScoredImage& scored : neighbours[i]) {
      G3AR_CHECK_ARG(scored.image_id < n, "similarity order: image {} lists image {} of {}", i, scored.image_id, n);
      G3AR_CHECK_ARG(std::isfinite(scored.score), "similarity order: image {} scores image {} as {}", i,
                     scored.image_id, scored.score);
      if (scored.image_id == i) continue;
      for (const auto& [a, b] : {std::pair<size_t, image_t>(i, scored.image_id),
                                 std::pair<size_t, image_t>(scored.image_id, static_cast<image_t>(i))}) {
        auto [it, inserted] = links[a].emplace(b, scored.score);
        if (!inserted) it->second = std::max(it->second, scored.score);
      }
    }
  }
  std::vector<std::vector<ScoredImage>> sorted(n);
  for (size_t i = 0; i < n; ++i) {
    for (const auto& [image, score] : links[i]) sorted[i].push_back({image, score});
    std::sort(sorted[i].begin(), sorted[i].end(), [](const ScoredImage& a, const ScoredImage& b) {
      return a.score != b.score ? a.score > b.score : a.image_id < b.image_id;
    });
  }
  image_t start = 0;
  double lowest = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < n; ++i) {
    const double best = sorted[i].empty() ? -std::numeric_limits<double>::infinity() : sorted[i].front().score;
    if (best < lowest) {
      lowest = best;
      start = static_cast<image_t>(i);
    }
  }
  // Frontier of links from visited images: (score, -id) max-heap, stale entries skipped.
  using Entry = std::pair<double, int64_t>;
  std::priority_queue<Entry> frontier;
  std::vector<uint8_t> visited(n, 0);
  std::vector<size_t> cursor(n, 0);  // first possibly unvisited entry of each sorted list
  std::vector<image_t> order;
  order.reserve(n);
  image_t next_unlinked = 0;
  image_t current = start;
  while (true) {
    visited[current] = 1;
    order.push_back(current);
    if (order.size() == n) break;
    for (const ScoredImage& scored : sorted[current]) {
      if (!visited[scored.image_id]) frontier.emplace(scored.score, -static_cast<int64_t>(scored.image_id));
    }
    size_t& k = cursor[current];
    while (k < sorted[current].size() && visited[sorted[current][k].image_id]) ++k;
    if (k < sorted[current].size()) {
      current = sorted[current][k].image_id;
      continue;
    }
    while (!frontier.empty() && visited[-frontier.top().second]) frontier.pop();
    if (!frontier.empty()) {
      current = static_cast<image_t>(-frontier.top().second);
      frontier.pop();
      continue;
    }
    while (visited[next_unlinked]) ++next_unlinked;
    current = next_unlinked;
  }
  return order;
}

const char* ChunkingMethodName(ChunkingMethod method) {
  switch (method) {
    case ChunkingMethod::kGraph:
      return "graph";
    case ChunkingMethod::kSequential:
      return "sequential";
    case ChunkingMethod::kSimilarity:
      return "similarity";
  }
  return "unknown";
}

ChunkingMethod ChunkingMethodFromName(const std::string& name) {
  return EnumFromName(name, std::array{ChunkingMethod::kGraph, ChunkingMethod::kSequential, ChunkingMethod::kSimilarity},
                      &ChunkingMethodName, "chunking method");
}

}  // namespace g3ar
