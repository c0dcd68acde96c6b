#include "g3ar/graph/graph_builder.h"

#include <algorithm>
#include <chrono>
#include <map>
#include <set>

#include <Eigen/LU>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/stopwatch.h"
#include "g3ar/core/threading.h"

namespace g3ar {

void RetrievalCandidateOptions::Check() const {
  G3AR_CHECK_ARG(k >= 0 && keep >= 0 && keep <= std::max(k, 0) && ratio >= 1,
                 "retrieval candidates need 0 <= keep <= k and ratio >= 1, got k={} keep={} ratio={}", k,
                 keep, ratio);
}

GraphBuilderOptions GraphBuilderOptions::Preset(const std::string& name) {
  GraphBuilderOptions options;
  if (name == "paper") return options;
  if (name == "wide") {
    options.retrieval = {300, 40, 10};
    return options;
  }
  G3AR_THROW_ARG("unknown graph preset '{}' (paper | wide)", name);
}

void PredictedPropagationOptions::Check() const {
  G3AR_CHECK_ARG(min_overlap > 0 && min_overlap <= 1 && max_per_image >= 1 && max_rounds >= 1,
                 "predicted propagation needs min_overlap in (0, 1], max_per_image >= 1 and max_rounds >= 1, got "
                 "{}, {}, {}", min_overlap, max_per_image, max_rounds);
}

void GraphBuilderOptions::Check() const {
  predicted.Check();
  G3AR_CHECK_ARG(temporal_window >= 0, "temporal_window must be >= 0, got {}", temporal_window);
  G3AR_CHECK_ARG(min_weak_pair_inliers >= 0, "min_weak_pair_inliers must be >= 0, got {}", min_weak_pair_inliers);
  G3AR_CHECK_ARG(feature_memory_mb >= 1, "feature_memory_mb must be >= 1, got {}", feature_memory_mb);
  retrieval.Check();
  verification.Check();
}

std::vector<CandidatePair> TemporalCandidates(const ImageCollection& images, int window) {
  std::vector<CandidatePair> pairs;
  for (sequence_t s = 0; s < images.NumSequences(); ++s) {
    const std::vector<image_t>& ids = images.SequenceImages(s);
    for (size_t a = 0; a < ids.size(); ++a) {
      if (!images.Image(ids[a]).has_frame) continue;
      for (size_t b = a + 1; b < ids.size() && static_cast<int>(b - a) <= window; ++b) {
        if (!images.Image(ids[b]).has_frame) continue;
        if (images.Image(ids[b]).frame - images.Image(ids[a]).frame > window) break;
        pairs.push_back({ids[a], ids[b], EdgeKind::kTemporal});
      }
    }
  }
  return pairs;
}

std::vector<CandidatePair> PropagationCandidates(const ProximityGraph& g0,
                                                 const std::vector<std::pair<image_t, image_t>>& retrieval_edges,
                                                 const std::vector<std::pair<image_t, image_t>>& tried) {
  std::set<uint64_t> excluded;
  for (const auto& [a, b] : tried) excluded.insert(PairKey(a, b));
  std::set<uint64_t> proposed;
  std::vector<CandidatePair> pairs;
  const auto propose_from = [&](image_t i, image_t j) {
    for (uint32_t e : g0.IncidentEdges(j)) {
      const ProximityEdge& edge = g0.edges()[e];
      const image_t n = edge.image_id1 == j ? edge.image_id2 : edge.image_id1;
      if (n == i || g0.FindEdge(i, n) || excluded.count(PairKey(i, n))) continue;
      if (proposed.insert(PairKey(i, n)).second) {
        pairs.push_back({std::min(i, n), std::max(i, n), EdgeKind::kPropagation});
      }
    }
  };
  for (const auto& [i, j] : retrieval_edges) {
    propose_from(i, j);  // i -> j
    propose_from(j, i);  // retrieval edges are undirected once verified
  }
  std::sort(pairs.begin(), pairs.end(), [](const CandidatePair& a, const CandidatePair& b) {
    return a.image_id1 != b.image_id1 ? a.image_id1 < b.image_id1 : a.image_id2 < b.image_id2;
  });
  return pairs;
}

std::vector<CandidatePair> PredictedPropagationCandidates(const ProximityGraph& graph,
                                                          const std::unordered_map<uint64_t, Eigen::Matrix3d>& homographies,
                                                          const std::set<uint64_t>& tried,
                                                          const PredictedPropagationOptions& options) {
  options.Check();
  const size_t n = graph.NumImages();
  // The homography from a's normalised coordinates to b's, if the edge has one.
  const auto oriented = [&](image_t a, image_t b, Eigen::Matrix3d* H) {
    const auto it = homographies.find(PairKey(a, b));
    if (it == homographies.end() || it->second.isZero()) return false;
    *H = a < b ? it->second : Eigen::Matrix3d(it->second.inverse());
    return H->allFinite();
  };
  // Best predicted overlap of each pair two edges apart, i < k, over every middle image j.
  std::vector<std::unordered_map<image_t, double>> best(n);
  for (image_t j = 0; j < n; ++j) {
    std::vector<std::pair<image_t, Eigen::Matrix3d>> to_j;  // (i, H_i->j) for the neighbours i of j
    for (uint32_t e : graph.IncidentEdges(j)) {
      const ProximityEdge& edge = graph.edges()[e];
      const image_t i = edge.image_id1 == j ? edge.image_id2 : edge.image_id1;
      Eigen::Matrix3d H;
      if (oriented(i, j, &H)) to_j.emplace_back(i, H);
    }
    for (size_t a = 0; a < to_j.size(); ++a) {
      for (size_t b = 0; b < to_j.size(); ++b) {
        const image_t i = to_j[a].first, k = to_j[b].first;
        if (i >= k || tried.count(PairKey(i, k)) || graph.FindEdge(i, k)) continue;
        // i -> j -> k: H_j->k H_i->j, with H_j->k the inverse of k's H_k->j.
        const Eigen::Matrix3d H = to_j[b].second.inverse() * to_j[a].second;
        const double overlap = PredictedOverlap(H);
        if (overlap < options.min_overlap) continue;
        double& kept = best[i][k];
        kept = std::max(kept, overlap);
      }
    }
  }
  // Each image's best max_per_image (a pair counts for both of its images).
  std::vector<std::vector<std::pair<double, image_t>>> ranked(n);
  for (image_t i = 0; i < n; ++i) {
    for (const auto& [k, overlap] : best[i]) {
      ranked[i].emplace_back(overlap, k);
      ranked[k].emplace_back(overlap, i);
    }
  }
  std::set<uint64_t> chosen;
  for (image_t i = 0; i < n; ++i) {
    std::vector<std::pair<double, image_t>>& list = ranked[i];
    std::sort(list.begin(), list.end(), [](const auto& x, const auto& y) {
      return x.first != y.first ? x.first > y.first : x.second < y.second;
    });
    for (size_t r = 0; r < list.size() && r < static_cast<size_t>(options.max_per_image); ++r) {
      chosen.insert(PairKey(i, list[r].second));
    }
  }
  std::vector<CandidatePair> pairs;
  pairs.reserve(chosen.size());
  for (uint64_t key : chosen) {  // PairKey order: (smaller id, larger id)
    pairs.push_back({static_cast<image_t>(key >> 32), static_cast<image_t>(key & 0xFFFFFFFF), EdgeKind::kPropagation});
  }
  return pairs;
}

GraphBuildResult BuildProximityGraph(const ImageCollection& images, const FeatureStore& store,
                                     const Matcher& matcher, const Retriever* retriever,
                                     const GraphBuilderOptions& options, GraphExecutor* executor) {
  options.Check();
  const size_t n = images.NumImages();
  GraphBuildResult result;
  result.graph = ProximityGraph(n);
  GraphStats& stats = result.stats;

  LocalGraphExecutor local;
  GraphExecutor& run = executor != nullptr ? *executor : local;
  GraphTasks tasks;
  tasks.images = &images;
  tasks.store = &store;
  tasks.matcher = &matcher;
  tasks.verification = options.verification;
  tasks.num_threads = options.num_threads;
  tasks.feature_memory_mb = options.feature_memory_mb;

  auto start = std::chrono::steady_clock::now();
  run.ExtractFeatures(tasks);
  stats.feature_seconds = SecondsSince(start);
  start = std::chrono::steady_clock::now();

  std::set<uint64_t> tried;
  std::unordered_map<uint64_t, Eigen::Matrix3d> homographies;  // of the edges, smaller id's to larger's
  std::map<uint64_t, VerificationResult> failed;  // sub-threshold results, for reconnection
  size_t round = 0;
  const auto verify = [&](std::vector<CandidatePair> pairs, const char* label) {
    // Drop pairs tried before (a pair is verified once, under the first kind that proposed it).
    std::vector<CandidatePair> fresh;
    for (const CandidatePair& p : pairs) {
      if (p.image_id1 == p.image_id2) continue;
      if (tried.insert(PairKey(p.image_id1, p.image_id2)).second) fresh.push_back(p);
    }
    for (const CandidatePair& p : fresh) ++stats.proposed[static_cast<int>(p.kind)];
    std::vector<VerificationResult> results = run.Verify(tasks, round++, fresh, label);
    G3AR_CHECK_ARG(results.size() == fresh.size(), "graph executor: {} results for {} pairs ({})", results.size(),
                   fresh.size(), label);
    stats.pairs_tried += fresh.size();
    std::vector<std::pair<image_t, image_t>> verified;
    for (size_t k = 0; k < fresh.size(); ++k) {
      const CandidatePair& p = fresh[k];
      VerificationResult& r = results[k];
      if (p.image_id1 > p.image_id2) {
        for (auto& m : r.inliers) std::swap(m.first, m.second);  // smaller image id first
      }
      result.attempts.push_back({std::min(p.image_id1, p.image_id2), std::max(p.image_id1, p.image_id2), p.kind,
                                 r.num_matches, r.num_inliers, r.weight, r.guided});
      if (!r.verified) {
        if (r.num_inliers > 0) failed.emplace(PairKey(p.image_id1, p.image_id2), std::move(r));
        continue;
      }
      ProximityEdge edge{p.image_id1, p.image_id2, p.kind, r.num_inliers, std::max(r.coverage1, r.coverage2), r.weight};
      result.graph.AddEdge(edge);
      if (!r.H.isZero()) {
        homographies[PairKey(p.image_id1, p.image_id2)] = p.image_id1 < p.image_id2 ? r.H : Eigen::Matrix3d(r.H.inverse());
      }
      ++stats.verified[static_cast<int>(p.kind)];
      result.inlier_matches[PairKey(p.image_id1, p.image_id2)] = std::move(r.inliers);
      verified.emplace_back(p.image_id1, p.image_id2);
    }
    return verified;
  };

  std::vector<CandidatePair> first_round = TemporalCandidates(images, options.temporal_window);
  std::vector<std::vector<ScoredImage>> retrieved;
  if (retriever != nullptr && options.retrieval.k > 0) {
    retrieved = run.Retrieve(tasks, *retriever, options.retrieval.k, options.temporal_window);
    G3AR_CHECK_ARG(retrieved.size() == n, "retriever returned {} lists for {} images", retrieved.size(), n);
    for (image_t i = 0; i < n; ++i) {
      for (size_t r = 0; r < retrieved[i].size() && r < static_cast<size_t>(options.retrieval.keep); ++r) {
        first_round.push_back({i, retrieved[i][r].image_id, EdgeKind::kRetrieval});
      }
    }
  }
  std::vector<std::pair<image_t, image_t>> verified = verify(first_round, "verify");
  std::vector<std::pair<image_t, image_t>> retrieval_edges;
  for (const auto& [a, b] : verified) {
    if (result.graph.edges()[*result.graph.FindEdge(a, b)].kind == EdgeKind::kRetrieval) retrieval_edges.emplace_back(a, b);
  }
  // Second retrieval round for images whose first candidates all failed.
  if (!retrieved.empty() && options.retrieval.ratio > 1) {
    std::vector<uint8_t> has_retrieval(n, 0);
    for (const auto& [a, b] : retrieval_edges) has_retrieval[a] = has_retrieval[b] = 1;
    std::vector<CandidatePair> second_round;
    const size_t last = static_cast<size_t>(options.retrieval.keep) * options.retrieval.ratio;
    for (image_t i = 0; i < n; ++i) {
      if (has_retrieval[i]) continue;
      for (size_t r = options.retrieval.keep; r < retrieved[i].size() && r < last; ++r) {
        second_round.push_back({i, retrieved[i][r].image_id, EdgeKind::kRetrieval});
      }
    }
    for (const auto& edge : verify(second_round, "verify (retrieval, round 2)")) retrieval_edges.push_back(edge);
  }
  if (options.propagation && !retrieval_edges.empty()) {
    std::vector<std::pair<image_t, image_t>> tried_pairs;
    for (uint64_t key : tried) tried_pairs.emplace_back(static_cast<image_t>(key >> 32), static_cast<image_t>(key & 0xFFFFFFFF));
    const ProximityGraph g0 = result.graph;
    verify(PropagationCandidates(g0, retrieval_edges, tried_pairs), "verify (propagation)");
  }
  if (options.predicted.enabled) {
    for (int r = 0; r < options.predicted.max_rounds; ++r) {
      std::vector<CandidatePair> pairs =
          PredictedPropagationCandidates(result.graph, homographies, tried, options.predicted);
      if (pairs.empty()) break;
      verify(std::move(pairs), "verify (predicted propagation)");
    }
  }
  if (options.reconnect) {
    // Join components through their best sub-threshold pair, strongest first.
    std::vector<std::pair<double, uint64_t>> ranked;
    for (const auto& [key, r] : failed) ranked.emplace_back(r.weight, key);
    std::sort(ranked.rbegin(), ranked.rend());
    std::vector<uint32_t> label = result.graph.ComponentLabels();
    for (const auto& [weight, key] : ranked) {
      const image_t a = static_cast<image_t>(key >> 32), b = static_cast<image_t>(key & 0xFFFFFFFF);
      if (label[a] == label[b] || weight <= 0) continue;
      VerificationResult& r = failed[key];
      result.graph.AddEdge({a, b, EdgeKind::kReconnection, r.num_inliers, std::max(r.coverage1, r.coverage2), r.weight});
      result.inlier_matches[key] = std::move(r.inliers);
      ++stats.verified[static_cast<int>(EdgeKind::kReconnection)];
      label = result.graph.ComponentLabels();
    }
  }
  if (options.min_weak_pair_inliers > 0) {
    for (auto& [key, r] : failed) {
      if (r.inliers.size() >= static_cast<size_t>(options.min_weak_pair_inliers) &&
          result.inlier_matches.count(key) == 0) {
        result.weak_matches.emplace(key, std::move(r.inliers));
      }
    }
  }
  stats.verification_seconds = SecondsSince(start);
  stats.components = result.graph.Components().size();
  LogInfo("proximity graph: {} images, {} edges ({} temporal, {} retrieval, {} propagation), {} pairs verified "
          "in {:.1f} s, {} components",
          n, result.graph.NumEdges(), stats.verified[0], stats.verified[1], stats.verified[2], stats.pairs_tried,
          stats.verification_seconds, stats.components);
  return result;
}

}  // namespace g3ar

namespace g3ar {
namespace {
constexpr char kMatchesMagic[] = "G3ARMTCH";
constexpr uint32_t kMatchesVersion = 2;  // 2: weak pairs' matches after the edges'

// Matches sorted by key, so the file does not depend on hash-map order.
void WriteMatches(const std::unordered_map<uint64_t, std::vector<std::pair<uint32_t, uint32_t>>>& all,
                  BinaryWriter* writer) {
  writer->Write<uint64_t>(all.size());
  std::vector<uint64_t> keys;
  for (const auto& [key, matches] : all) keys.push_back(key);
  std::sort(keys.begin(), keys.end());
  for (uint64_t key : keys) {
    writer->Write<uint64_t>(key);
    const auto& matches = all.at(key);
    std::vector<uint32_t> flat;
    flat.reserve(2 * matches.size());
    for (const auto& [a, b] : matches) {
      flat.push_back(a);
      flat.push_back(b);
    }
    writer->WriteVector(flat);
  }
}

void ReadMatches(BinaryReader* reader, uint64_t num_images, const std::filesystem::path& path,
                 std::unordered_map<uint64_t, std::vector<std::pair<uint32_t, uint32_t>>>* all) {
  const uint64_t num_pairs = reader->ReadCount("matches", 16);
  for (uint64_t p = 0; p < num_pairs; ++p) {
    const uint64_t key = reader->Read<uint64_t>("pair key");
    const auto first = static_cast<image_t>(key >> 32), second = static_cast<image_t>(key & 0xffffffffu);
    G3AR_CHECK_ARG(first < second && second < num_images, "{}: bad pair ({}, {})", path.string(), first, second);
    const std::vector<uint32_t> flat = reader->ReadVector<uint32_t>("inliers");
    G3AR_CHECK_ARG(flat.size() % 2 == 0, "{}: odd inlier list for pair ({}, {})", path.string(), first, second);
    auto& matches = (*all)[key];
    matches.reserve(flat.size() / 2);
    for (size_t k = 0; k < flat.size(); k += 2) matches.emplace_back(flat[k], flat[k + 1]);
  }
}
}  // namespace

void SaveGraphBuildResult(const GraphBuildResult& result, const std::filesystem::path& folder) {
  std::filesystem::create_directories(folder);
  result.graph.Save(folder / "graph.g3g");
  BinaryWriter writer;
  writer.Write<uint64_t>(result.graph.NumImages());
  WriteMatches(result.inlier_matches, &writer);
  WriteMatches(result.weak_matches, &writer);
  writer.Write<uint64_t>(result.attempts.size());
  for (const PairAttempt& attempt : result.attempts) {
    writer.Write<uint32_t>(attempt.image_id1);
    writer.Write<uint32_t>(attempt.image_id2);
    writer.Write<uint8_t>(static_cast<uint8_t>(attempt.kind));
    writer.Write<uint32_t>(attempt.num_matches);
    writer.Write<uint32_t>(attempt.num_inliers);
    writer.Write<double>(attempt.weight);
    writer.Write<uint8_t>(attempt.guided ? 1 : 0);
  }
  const GraphStats& stats = result.stats;
  std::vector<uint64_t> proposed(stats.proposed.begin(), stats.proposed.end());
  std::vector<uint64_t> verified(stats.verified.begin(), stats.verified.end());
  writer.WriteVector(proposed);
  writer.WriteVector(verified);
  writer.Write<uint64_t>(stats.pairs_tried);
  writer.Write<double>(stats.feature_seconds);
  writer.Write<double>(stats.verification_seconds);
  writer.Write<uint64_t>(stats.components);
  WriteBinaryFile(folder / "matches.g3m", kMatchesMagic, kMatchesVersion, writer.buffer());
}

GraphBuildResult LoadGraphBuildResult(const std::filesystem::path& folder) {
  GraphBuildResult result;
  result.graph = ProximityGraph::Load(folder / "graph.g3g");
  const std::filesystem::path path = folder / "matches.g3m";
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kMatchesMagic, kMatchesVersion, &version);
  BinaryReader reader(payload, path.string());
  const uint64_t num_images = reader.Read<uint64_t>("num_images");
  G3AR_CHECK_ARG(num_images == result.graph.NumImages(), "{}: matches for {} images, graph of {}", path.string(),
                 num_images, result.graph.NumImages());
  ReadMatches(&reader, num_images, path, &result.inlier_matches);
  if (version >= 2) ReadMatches(&reader, num_images, path, &result.weak_matches);
  for (const auto& [key, matches] : result.weak_matches) {
    G3AR_CHECK_ARG(result.inlier_matches.count(key) == 0, "{}: pair ({}, {}) is both an edge and a weak pair",
                   path.string(), key >> 32, key & 0xffffffffu);
  }
  const uint64_t num_attempts = reader.ReadCount("attempts", 26);
  result.attempts.resize(num_attempts);
  for (PairAttempt& attempt : result.attempts) {
    attempt.image_id1 = reader.Read<uint32_t>("image_id1");
    attempt.image_id2 = reader.Read<uint32_t>("image_id2");
    const uint8_t kind = reader.Read<uint8_t>("kind");
    G3AR_CHECK_ARG(kind < kNumEdgeKinds, "{}: bad edge kind {}", path.string(), kind);
    attempt.kind = static_cast<EdgeKind>(kind);
    attempt.num_matches = reader.Read<uint32_t>("num_matches");
    attempt.num_inliers = reader.Read<uint32_t>("num_inliers");
    attempt.weight = reader.Read<double>("weight");
    attempt.guided = reader.Read<uint8_t>("guided") != 0;
    G3AR_CHECK_ARG(attempt.image_id1 < num_images && attempt.image_id2 < num_images, "{}: attempt outside the images",
                   path.string());
  }
  const auto proposed = reader.ReadVector<uint64_t>("proposed");
  const auto verified = reader.ReadVector<uint64_t>("verified");
  G3AR_CHECK_ARG(proposed.size() == kNumEdgeKinds && verified.size() == kNumEdgeKinds, "{}: bad statistics",
                 path.string());
  result.stats.proposed.assign(proposed.begin(), proposed.end());
  result.stats.verified.assign(verified.begin(), verified.end());
  result.stats.pairs_tried = reader.Read<uint64_t>("pairs_tried");
  result.stats.feature_seconds = reader.Read<double>("feature_seconds");
  result.stats.verification_seconds = reader.Read<double>("verification_seconds");
  result.stats.components = reader.Read<uint64_t>("components");
  reader.ExpectEnd();
  for (const ProximityEdge& edge : result.graph.edges()) {
    G3AR_CHECK_ARG(result.inlier_matches.count(PairKey(edge.image_id1, edge.image_id2)) != 0,
                   "{}: no matches for edge ({}, {})", path.string(), edge.image_id1, edge.image_id2);
  }
  return result;
}

}  // namespace g3ar
