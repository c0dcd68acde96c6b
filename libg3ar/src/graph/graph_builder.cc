#include "g3ar/graph/graph_builder.h"

#include <algorithm>
#include <chrono>
#include <map>
#include <set>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace {

double Seconds(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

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
  G3AR_CHECK_ARG(false, "unknown graph preset '{}' (paper | wide)", name);
  return options;
}

void GraphBuilderOptions::Check() const {
  G3AR_CHECK_ARG(temporal_window >= 0, "temporal_window must be >= 0, got {}", temporal_window);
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

GraphBuildResult BuildProximityGraph(const ImageCollection& images, const FeatureStore& store,
                                     const Matcher& matcher, const Retriever* retriever,
                                     const GraphBuilderOptions& options) {
  options.Check();
  const size_t n = images.NumImages();
  GraphBuildResult result;
  result.graph = ProximityGraph(n);
  GraphStats& stats = result.stats;

  auto start = std::chrono::steady_clock::now();
  store.ExtractAll(images, options.num_threads);
  // Held in memory while verifying: about features x descriptor size x 4 bytes per image.
  std::vector<ImageFeatures> features(n);
  ParallelFor(n, options.num_threads, [&](size_t i) { features[i] = store.Get(images, static_cast<image_t>(i)); });
  stats.feature_seconds = Seconds(start);
  start = std::chrono::steady_clock::now();

  std::set<uint64_t> tried;
  std::map<uint64_t, VerificationResult> failed;  // sub-threshold results, for reconnection
  const auto verify = [&](std::vector<CandidatePair> pairs, const char* label) {
    // Drop pairs tried before (a pair is verified once, under the first kind that proposed it).
    std::vector<CandidatePair> fresh;
    for (const CandidatePair& p : pairs) {
      if (p.image_id1 == p.image_id2) continue;
      if (tried.insert(PairKey(p.image_id1, p.image_id2)).second) fresh.push_back(p);
    }
    for (const CandidatePair& p : fresh) ++stats.proposed[static_cast<int>(p.kind)];
    std::vector<VerificationResult> results(fresh.size());
    ProgressReporter progress(label, fresh.size());
    ParallelFor(fresh.size(), options.num_threads, [&](size_t k) {
      const ImageFeatures& a = features[fresh[k].image_id1];
      const ImageFeatures& b = features[fresh[k].image_id2];
      results[k] = VerifyPair(a, b, matcher, options.verification);
      progress.Advance();
    });
    progress.Finish();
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
      ++stats.verified[static_cast<int>(p.kind)];
      result.inlier_matches[PairKey(p.image_id1, p.image_id2)] = std::move(r.inliers);
      verified.emplace_back(p.image_id1, p.image_id2);
    }
    return verified;
  };

  std::vector<CandidatePair> first_round = TemporalCandidates(images, options.temporal_window);
  std::vector<std::vector<ScoredImage>> retrieved;
  if (retriever != nullptr && options.retrieval.k > 0) {
    retrieved = retriever->Retrieve(images, options.retrieval.k, options.temporal_window);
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
  stats.verification_seconds = Seconds(start);
  stats.components = result.graph.Components().size();
  LogInfo("proximity graph: {} images, {} edges ({} temporal, {} retrieval, {} propagation), {} pairs verified "
          "in {:.1f} s, {} components",
          n, result.graph.NumEdges(), stats.verified[0], stats.verified[1], stats.verified[2], stats.pairs_tried,
          stats.verification_seconds, stats.components);
  return result;
}

}  // namespace g3ar
