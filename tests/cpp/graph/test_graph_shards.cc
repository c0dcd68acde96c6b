// The graph stage by shards through files (graph_shards.h): the local run's graph, pair for pair,
// and every way a batch run goes wrong refused or reported.
#include <fstream>

#include <catch2/catch.hpp>

#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/graph/graph_shards.h"
#include "g3ar/synth/survey.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

void RequireSameGraph(const GraphBuildResult& got, const GraphBuildResult& want) {
  REQUIRE(got.graph.NumEdges() == want.graph.NumEdges());
  for (size_t e = 0; e < want.graph.NumEdges(); ++e) {
    const ProximityEdge& a = got.graph.edges()[e];
    const ProximityEdge& b = want.graph.edges()[e];
    REQUIRE(a.image_id1 == b.image_id1);
    REQUIRE(a.image_id2 == b.image_id2);
    REQUIRE(a.kind == b.kind);
    REQUIRE(a.num_inliers == b.num_inliers);
    REQUIRE(a.coverage == b.coverage);
    REQUIRE(a.weight == b.weight);
  }
  REQUIRE(got.inlier_matches == want.inlier_matches);
  REQUIRE(got.weak_matches == want.weak_matches);
  REQUIRE(got.attempts.size() == want.attempts.size());
  for (size_t k = 0; k < want.attempts.size(); ++k) {
    const PairAttempt& a = got.attempts[k];
    const PairAttempt& b = want.attempts[k];
    REQUIRE(a.image_id1 == b.image_id1);
    REQUIRE(a.image_id2 == b.image_id2);
    REQUIRE(a.kind == b.kind);
    REQUIRE(a.num_matches == b.num_matches);
    REQUIRE(a.num_inliers == b.num_inliers);
    REQUIRE(a.weight == b.weight);
  }
  REQUIRE(got.stats.proposed == want.stats.proposed);
  REQUIRE(got.stats.verified == want.stats.verified);
  REQUIRE(got.stats.pairs_tried == want.stats.pairs_tried);
}

struct TinyGraph {
  fs::path root;
  ImageCollection images;
  SiftMatcher matcher;
  GraphBuilderOptions options;

  explicit TinyGraph(const std::string& name)
      : root(testing::FreshTempDir(name)), images(Write(root)), matcher(Sift()) {
    options.num_threads = 2;
  }

  static ImageCollection Write(const fs::path& root) {
    const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
    DatasetWriteOptions write;
    write.point_spacing = 5.0;
    survey.WriteDataset(root / "ds", write);
    return ImageCollection::FromDataset(root / "ds");
  }
  static SiftMatcherOptions Sift() {
    SiftMatcherOptions sift;
    sift.max_features = 1024;
    return sift;
  }
  GraphBuildResult Build(const fs::path& features, GraphExecutor* executor) const {
    const FeatureStore store(features, matcher);
    const VladRetriever retriever(store);
    return BuildProximityGraph(images, store, matcher, &retriever, options, executor);
  }
  GraphBuildResult Shard(int index, int count, const std::string& fingerprint = "fp") const {
    ShardedGraphExecutor shard(root / "shards", fingerprint, GraphShard{index, count});
    return Build(root / "features_sharded", &shard);
  }
  GraphBuildResult Gather(const std::string& fingerprint = "fp") const {
    ShardedGraphExecutor gather(root / "shards", fingerprint, std::nullopt);
    return Build(root / "features_sharded", &gather);
  }
};

}  // namespace

TEST_CASE("graph shards: parsing I/N") {
  REQUIRE(ParseGraphShard("0/1").index == 0);
  REQUIRE(ParseGraphShard("3/8").count == 8);
  for (const char* bad : {"", "3", "8/8", "-1/4", "1/0", "a/4", "1/4/2", "/4", "1/"}) {
    INFO(bad);
    REQUIRE_THROWS_AS(ParseGraphShard(bad), std::invalid_argument);
  }
}

TEST_CASE("graph shards on the tiny survey: steps run by N processes and a gather give the local graph, pair for pair") {
  const TinyGraph tiny("graph_shards");
  const GraphBuildResult local = tiny.Build(tiny.root / "features", nullptr);
  REQUIRE(local.graph.NumEdges() > 50);

  // Before any shard: the gather says so.
  REQUIRE_THROWS_WITH(tiny.Gather(), Contains("features") && Contains("no shard has run"));
  // Features by 3 shards; one missing is reported by name, a shard run twice does nothing new.
  REQUIRE_THROWS_WITH(tiny.Shard(0, 3), Contains("shard 0/3 extracted the features of") && Contains("missing: 1,2"));
  REQUIRE_THROWS_WITH(tiny.Shard(2, 3), Contains("missing: 1"));
  REQUIRE_THROWS_AS(tiny.Gather(), GraphShardsPending);
  REQUIRE_THROWS_WITH(tiny.Gather(), Contains("2 of 3 shards done, missing: 1"));
  REQUIRE_THROWS_WITH(tiny.Shard(2, 3), Contains("was done before"));
  // A shard of another count for the same step is refused, as are files of two counts.
  REQUIRE_THROWS_AS(tiny.Shard(1, 4), std::invalid_argument);
  fs::copy_file(tiny.root / "shards" / "features.0-of-3.g3s", tiny.root / "shards" / "features.1-of-4.g3s");
  REQUIRE_THROWS_WITH(tiny.Gather(), Contains("different shard counts"));
  fs::remove(tiny.root / "shards" / "features.1-of-4.g3s");
  REQUIRE_THROWS_AS(tiny.Shard(1, 3), GraphShardDone);

  // The rounds by 2 shards each, gathered after every step, until the gather builds the graph.
  std::optional<GraphBuildResult> sharded;
  size_t steps = 1, shard_runs = 3;
  while (!sharded) {
    REQUIRE(steps < 8);
    try {
      sharded = tiny.Gather();
    } catch (const GraphShardsPending& pending) {
      CAPTURE(pending.what());
      REQUIRE_THROWS_AS(tiny.Shard(1, 2), GraphShardDone);
      REQUIRE_THROWS_WITH(tiny.Shard(0, 2), Contains("the step is complete"));
      shard_runs += 2;
      ++steps;
    }
  }
  CAPTURE(steps, shard_runs);
  REQUIRE(steps >= 3);  // features, then at least the first round and propagation
  RequireSameGraph(*sharded, local);
  REQUIRE(fs::exists(tiny.root / "shards" / "retrieval.g3s"));

  // A shard of other options or images (its fingerprint) is refused, so is a damaged file.
  REQUIRE_THROWS_WITH(tiny.Gather("other"), Contains("other options or images"));
  const fs::path round0 = tiny.root / "shards" / "round0.0-of-2.g3s";
  REQUIRE(fs::exists(round0));
  fs::resize_file(round0, fs::file_size(round0) - 9);
  REQUIRE_THROWS_AS(tiny.Gather(), std::invalid_argument);
}

TEST_CASE("verification results cross processes as bytes: every field back, damage refused") {
  std::vector<CandidatePair> pairs = {{0, 5, EdgeKind::kTemporal}, {7, 2, EdgeKind::kRetrieval}, {3, 4, EdgeKind::kPropagation}};
  std::vector<VerificationResult> results(3);
  results[0].num_matches = 120;
  results[0].num_inliers = 3;
  results[0].coverage1 = 0.25;
  results[0].coverage2 = 0.5;
  results[0].weight = 1.5;
  results[0].verified = true;
  results[0].guided = true;
  results[0].F << 1, 2, 3, 4, 5, 6, 7, 8, 9;
  results[0].H << 1.5, 0.25, -0.5, 0.125, 0.75, 0.0625, 1e-3, -2e-3, 1;
  results[0].inliers = {{1, 2}, {3, 4}, {5, 6}};
  results[1].num_matches = 9;  // too few to fit: no model, no inliers
  results[2].num_matches = 40;
  results[2].num_inliers = 1;
  results[2].weight = 0.1;
  results[2].inliers = {{9, 10}};
  const std::string bytes = EncodeVerifications(pairs, results);
  const std::vector<VerificationResult> back = DecodeVerifications(bytes, pairs, "test");
  REQUIRE(back.size() == 3);
  for (size_t k = 0; k < 3; ++k) {
    REQUIRE(back[k].num_matches == results[k].num_matches);
    REQUIRE(back[k].num_inliers == results[k].num_inliers);
    REQUIRE(back[k].coverage1 == results[k].coverage1);
    REQUIRE(back[k].coverage2 == results[k].coverage2);
    REQUIRE(back[k].weight == results[k].weight);
    REQUIRE(back[k].verified == results[k].verified);
    REQUIRE(back[k].guided == results[k].guided);
    REQUIRE(back[k].F == results[k].F);
    REQUIRE(back[k].H == results[k].H);
    REQUIRE(back[k].inliers == results[k].inliers);
  }
  // Other pairs, or the same in another order: refused.
  std::vector<CandidatePair> swapped = pairs;
  std::swap(swapped[0], swapped[1]);
  REQUIRE_THROWS_WITH(DecodeVerifications(bytes, swapped, "test"), Contains("is for pair (0, 5), expected (7, 2)"));
  REQUIRE_THROWS_AS(DecodeVerifications(bytes, {pairs[0]}, "test"), std::invalid_argument);
  // Every truncation and a byte appended: refused, never read past the end.
  for (size_t size = 0; size < bytes.size(); ++size) {
    INFO("truncated to " << size);
    REQUIRE_THROWS_AS(DecodeVerifications(bytes.substr(0, size), pairs, "test"), std::invalid_argument);
  }
  REQUIRE_THROWS_AS(DecodeVerifications(bytes + "x", pairs, "test"), std::invalid_argument);
  // An inlier count that disagrees with the list.
  results[2].num_inliers = 2;
  REQUIRE_THROWS_WITH(DecodeVerifications(EncodeVerifications(pairs, results), pairs, "test"),
                      Contains("inlier values for 2 inliers"));
  REQUIRE_THROWS_AS(EncodeVerifications(pairs, {results[0]}), std::invalid_argument);
}
