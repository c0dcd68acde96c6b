// The graph stage run by a batch system's array jobs (Slurm, PBS, a shell loop over ssh) through
// files in a shared folder (docs/distributed.md):
//
//   g3ar graph WS --gather               # once: records the images, says what to run
//   g3ar graph WS --shard $I/$N          # I = 0 .. N-1, in any order, anywhere, at once or not
//   g3ar graph WS --gather               # exit 0: the graph is built; 3: run the shards again
//
// The build has steps that depend on each other: the features, then each verification round
// (first, the second retrieval round, propagation). A shard process replays the build from the
// steps already complete (every shard's file present) and does its part of the first step that
// is not: the images [I n / N, (I + 1) n / N) of the features step, or the same slice of the
// round's pairs (in key order, so a shard loads few images), written to
// FOLDER/<step>.<I>-of-<N>.g3s; then it stops. A gather replays the complete steps and builds
// the graph when every step is complete, else reports the shards still missing. The retrieval
// lists, computed once the features are complete, are kept in FOLDER/retrieval.g3s.
//
// Refused (std::invalid_argument, naming the files): shard files of one step made for different
// N (a shard given twice with two counts), a file of other options or images (its fingerprint),
// a file whose pairs are not the slice this run expects, a damaged file.
#pragma once

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "g3ar/graph/graph_executor.h"

namespace g3ar {

struct GraphShard {
  int index = 0;  // I, 0-based
  int count = 1;  // N
};

// "I/N" with 0 <= I < N; std::invalid_argument otherwise.
GraphShard ParseGraphShard(const std::string& text);

// A shard did its part of a step (not an error): what() says which, and what is still missing.
class GraphShardDone : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A gather found a step incomplete: what() names the step and the shards still missing.
class GraphShardsPending : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class ShardedGraphExecutor : public GraphExecutor {
 public:
  // `fingerprint`: of the graph stage's inputs and options (files of another are refused);
  // `shard`: this process's part, nullopt for the gather.
  ShardedGraphExecutor(std::filesystem::path folder, std::string fingerprint, std::optional<GraphShard> shard);

  void ExtractFeatures(const GraphTasks& tasks) override;
  std::vector<std::vector<ScoredImage>> Retrieve(const GraphTasks& tasks, const Retriever& retriever, int top_k,
                                                 int exclude_temporal_window) override;
  std::vector<VerificationResult> Verify(const GraphTasks& tasks, size_t round, const std::vector<CandidatePair>& pairs,
                                         const std::string& label) override;

  const std::filesystem::path& folder() const { return folder_; }

 private:
  struct StepFiles;
  // The step's shard files: their count N and which of 0 .. N-1 are present (refuses mixed N).
  StepFiles Scan(const std::string& step) const;
  std::filesystem::path ShardPath(const std::string& step, int index, int count) const;
  // Stops the build: a shard's "done" or a gather's "pending", with the step's missing shards.
  [[noreturn]] void Stop(const std::string& step, const std::string& what, double seconds) const;

  std::filesystem::path folder_;
  std::string fingerprint_;
  std::optional<GraphShard> shard_;
  LocalGraphExecutor local_;
};

}  // namespace g3ar
