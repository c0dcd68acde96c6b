// Building the verified proximity graph (docs/graph.md):
//   G0 = Verify(temporal candidates + retrieval candidates); G = G0 + Verify(propagation).
// Candidate proposers:
// - temporal: images within +-temporal_window frames of the same flight (flights whose frame
//   order is unknown propose none);
// - retrieval (k, keep, ratio): the retriever returns each image's top k; the best `keep` are
//   verified; an image none of whose `keep` verified gets a second round with the candidates
//   ranked keep+1 .. keep*ratio (within the top k). Paper: (50, 5, 3); "wide": (300, 40, 10);
// - propagation: for each verified retrieval edge i -> j, i is proposed with every neighbour of j
//   in G0 not yet linked to (or tried with) i;
// - predicted propagation (optional, the fast preset's): pairs two edges apart whose composed
//   homographies predict an overlap, in rounds (PredictedPropagationOptions).
// Optional reconnection joins components through their best sub-threshold verified pair.
#pragma once

#include <filesystem>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "g3ar/features/feature_store.h"
#include "g3ar/graph/graph_executor.h"
#include "g3ar/graph/proximity_graph.h"
#include "g3ar/graph/verification.h"
#include "g3ar/retrieval/retriever.h"

namespace g3ar {

struct RetrievalCandidateOptions {
  int k = 50;     // images the retriever returns per image, best first (0: no retrieval pairs)
  int keep = 5;   // retrieved images verified per image in the first round, best first
  // An image none of whose `keep` verified gets a second round: its candidates ranked keep+1 ..
  // keep x ratio (within the top k). 1: no second round.
  int ratio = 3;
  void Check() const;
};

// Predicted propagation (docs/graph.md): every verified edge carries a homography between the two
// images' normalised coordinates (VerificationResult::H); composing the homographies of two edges
// i - j - k predicts how much i and k overlap (PredictedOverlap, the best over every such j). The
// pairs predicted to overlap by at least min_overlap, not yet tried, are verified, each image's
// best max_per_image; the new edges' homographies feed the next round, until a round proposes
// nothing or after max_rounds. Pairs predicted not to overlap are never tried.
struct PredictedPropagationOptions {
  bool enabled = false;
  double min_overlap = 0.3;
  int max_per_image = 20;
  int max_rounds = 4;
  void Check() const;
};

struct GraphBuilderOptions {
  // Temporal pairs: images at most this many frames apart in one flight (0: none); retrieval
  // skips these pairs.
  int temporal_window = 3;
  RetrievalCandidateOptions retrieval;  // retrieval pairs (k, keep, ratio); paper: 50, 5, 3
  // Propagation pairs: for each verified retrieval edge i -> j, i with j's neighbours in G0.
  bool propagation = true;
  PredictedPropagationOptions predicted;  // after the paper's propagation (off by default)
  // The paper's optional reconnection: join components through their best sub-threshold
  // verified pair, strongest first.
  bool reconnect = false;
  // Pairs verified with a fundamental matrix but below tau keep their inlier matches (not as
  // edges) when they have at least this many inliers (COLMAP's two-view min_num_inliers): the
  // global refinement builds its tracks from them too, so images that only tau-weak pairs tie
  // to their neighbours are still observed. 0: none kept.
  int min_weak_pair_inliers = 15;
  VerificationOptions verification;  // how a candidate pair is verified and weighted (w_ij, tau)
  int num_threads = -1;  // feature extraction and verification threads (<= 0: all cores)
  // Features held in memory while verifying (MiB; least recently used leave first). Pairs are
  // verified in image order, so a budget below the whole survey's features costs little.
  int feature_memory_mb = 1536;
  // "paper" (retrieval 50 / 5 / 3) or "wide" (300 / 40 / 10).
  static GraphBuilderOptions Preset(const std::string& name);
  void Check() const;
};

struct GraphStats {
  std::vector<size_t> proposed = std::vector<size_t>(kNumEdgeKinds, 0);  // by EdgeKind
  std::vector<size_t> verified = std::vector<size_t>(kNumEdgeKinds, 0);
  size_t pairs_tried = 0;
  double feature_seconds = 0, verification_seconds = 0;
  size_t components = 0;
};

// One verified candidate pair, kept or not (for statistics, reports and diagnosis).
struct PairAttempt {
  image_t image_id1 = kInvalidImageId, image_id2 = kInvalidImageId;  // image_id1 < image_id2
  EdgeKind kind = EdgeKind::kTemporal;  // the first proposer
  uint32_t num_matches = 0, num_inliers = 0;
  double weight = 0;
  bool guided = false;
};

struct GraphBuildResult {
  ProximityGraph graph;
  // Inlier matches of every edge, keyed by (min id << 32 | max id), indices (smaller id first).
  std::unordered_map<uint64_t, std::vector<std::pair<uint32_t, uint32_t>>> inlier_matches;
  // Inlier matches of the verified pairs below tau (GraphBuilderOptions::min_weak_pair_inliers),
  // keyed and ordered as inlier_matches; no key is in both.
  std::unordered_map<uint64_t, std::vector<std::pair<uint32_t, uint32_t>>> weak_matches;
  std::vector<PairAttempt> attempts;  // every pair verified, in verification order
  GraphStats stats;
};

// The candidates of one round of predicted propagation: each edge's homography in `homographies`
// (keyed by PairKey, mapping the smaller id's normalised coordinates to the larger's), pairs of
// images two edges apart, not linked in `graph` and not in `tried` (PairKey), predicted to
// overlap by >= options.min_overlap; each image's best options.max_per_image (overlap, then the
// other image's id); sorted by (image_id1, image_id2), image_id1 < image_id2.
std::vector<CandidatePair> PredictedPropagationCandidates(const ProximityGraph& graph,
                                                          const std::unordered_map<uint64_t, Eigen::Matrix3d>& homographies,
                                                          const std::set<uint64_t>& tried,
                                                          const PredictedPropagationOptions& options);

std::vector<CandidatePair> TemporalCandidates(const ImageCollection& images, int window);

// For each verified retrieval edge (i, j), (i, n) for n adjacent to j in `g0`, n != i, not linked
// to i in g0 and not in `tried`; sorted and unique.
std::vector<CandidatePair> PropagationCandidates(const ProximityGraph& g0,
                                                 const std::vector<std::pair<image_t, image_t>>& retrieval_edges,
                                                 const std::vector<std::pair<image_t, image_t>>& tried);

// `executor` runs the extraction, retrieval and each round's verification (graph_executor.h;
// null: a LocalGraphExecutor); every executor gives the same result.
GraphBuildResult BuildProximityGraph(const ImageCollection& images, const FeatureStore& store,
                                     const Matcher& matcher, const Retriever* retriever,
                                     const GraphBuilderOptions& options = {}, GraphExecutor* executor = nullptr);

// A graph stage's result on disk: FOLDER/graph.g3g (ProximityGraph::Save) and FOLDER/matches.g3m
// (inlier matches of every edge and of the weak pairs, every attempt, the statistics;
// docs/formats.md; version 1 files, without weak pairs, still load). Load throws
// std::invalid_argument on a damaged or mismatched file.
void SaveGraphBuildResult(const GraphBuildResult& result, const std::filesystem::path& folder);
GraphBuildResult LoadGraphBuildResult(const std::filesystem::path& folder);

}  // namespace g3ar
