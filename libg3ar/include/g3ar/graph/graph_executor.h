// Where the graph stage's independent work runs (docs/distributed.md). Feature extraction per
// image and verification per pair are tasks with deterministic results (OpenCV's MAGSAC starts
// from a fixed random state for every pair), so every executor gives the graph a local run
// gives; the rounds that depend on each other (retrieval, first verification, the second
// retrieval round, propagation) stay with BuildProximityGraph, which hands each round's pairs to
// the executor:
// - LocalGraphExecutor: this process's threads (the default);
// - ShardedGraphExecutor (graph_shards.h): a batch system's array jobs through files;
// - g3ar.distributed.RayGraphExecutor (Python): tasks on a Ray cluster.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "g3ar/core/image_collection.h"
#include "g3ar/features/feature_store.h"
#include "g3ar/graph/proximity_graph.h"
#include "g3ar/graph/verification.h"
#include "g3ar/retrieval/retriever.h"

namespace g3ar {

struct CandidatePair {
  image_t image_id1 = kInvalidImageId, image_id2 = kInvalidImageId;
  EdgeKind kind = EdgeKind::kTemporal;
};

// What a graph task needs: the images, their feature store (which extracts with its matcher), the
// matcher that matches, and how pairs are verified. Not owned.
struct GraphTasks {
  const ImageCollection* images = nullptr;
  const FeatureStore* store = nullptr;
  const Matcher* matcher = nullptr;
  VerificationOptions verification;
  int num_threads = -1;          // <= 0: all cores
  int feature_memory_mb = 1536;  // features cached while verifying (GraphBuilderOptions)
};

class GraphExecutor {
 public:
  virtual ~GraphExecutor() = default;
  // On return every image of tasks.images has features in tasks.store.
  virtual void ExtractFeatures(const GraphTasks& tasks) = 0;
  // The retriever's top-k lists (default: computed here).
  virtual std::vector<std::vector<ScoredImage>> Retrieve(const GraphTasks& tasks, const Retriever& retriever,
                                                         int top_k, int exclude_temporal_window);
  // The verification results of `pairs`, in their order. `round` numbers the builder's calls
  // (0, 1, ...); `label` names the round for progress and reports.
  virtual std::vector<VerificationResult> Verify(const GraphTasks& tasks, size_t round,
                                                 const std::vector<CandidatePair>& pairs,
                                                 const std::string& label) = 0;
};

// This process's threads; features cached across rounds within tasks.feature_memory_mb.
class LocalGraphExecutor : public GraphExecutor {
 public:
  LocalGraphExecutor();
  ~LocalGraphExecutor() override;
  void ExtractFeatures(const GraphTasks& tasks) override;
  std::vector<VerificationResult> Verify(const GraphTasks& tasks, size_t round, const std::vector<CandidatePair>& pairs,
                                         const std::string& label) override;

 private:
  struct Cache;
  std::unique_ptr<Cache> cache_;
};

// The indices of `pairs` in key order (smaller id, then larger; stable): the order a round is
// verified in, so a slice of it shares images.
std::vector<size_t> PairKeyOrder(const std::vector<CandidatePair>& pairs);

// Extracts (or finds stored) the features of `image_ids` (a task of a distributed run).
void ExtractImageFeatures(const GraphTasks& tasks, const std::vector<image_t>& image_ids);

// Verifies `pairs` here (a task of a distributed run): LocalGraphExecutor's results. A pair whose
// verification throws is named in the std::runtime_error.
std::vector<VerificationResult> VerifyPairs(const GraphTasks& tasks, const std::vector<CandidatePair>& pairs,
                                            const std::string& label = "verify");

// Verification results as bytes (docs/formats.md, "Verification results"): each pair's key, the
// counts, coverages, weight, verdict, F and inliers, so a result crosses processes and machines
// unchanged. Decode checks the pairs against `pairs` and throws std::invalid_argument on a
// damaged payload or other pairs.
std::string EncodeVerifications(const std::vector<CandidatePair>& pairs, const std::vector<VerificationResult>& results);
std::vector<VerificationResult> DecodeVerifications(const std::string& bytes, const std::vector<CandidatePair>& pairs,
                                                    const std::string& source);

}  // namespace g3ar
