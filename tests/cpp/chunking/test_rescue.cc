#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "g3ar/chunking/rescue.h"

using namespace g3ar;

TEST_CASE("rescue chunks: unregistered images grouped by graph edges, anchors by edges, weak pairs, then GPS") {
  // Ten images on a line 10 m apart (GPS); 2, 3 and 7 are unregistered; 9 has no link at all.
  std::vector<ImageInfo> infos(10);
  for (image_t i = 0; i < 10; ++i) {
    infos[i].image_id = i;
    infos[i].name = "img" + std::to_string(i) + ".jpg";
    infos[i].sequence_id = 0;
    infos[i].frame = static_cast<int>(i);
    infos[i].gps = GpsPosition{47.0 + i * 10.0 / 111195.0, 8.0, 400.0};
  }
  const ImageCollection images = ImageCollection::FromImages(infos, {"f"});
  GraphBuildResult graph;
  graph.graph = ProximityGraph(10);
  const auto edge = [&](image_t a, image_t b, double weight) {
    graph.graph.AddEdge({a, b, EdgeKind::kTemporal, static_cast<uint32_t>(weight), 1.0, weight});
  };
  edge(2, 3, 500);  // the two unregistered neighbours: one group
  edge(1, 2, 300);
  edge(3, 4, 400);
  edge(2, 5, 100);
  edge(6, 7, 50);
  PairAttempt weak;
  weak.image_id1 = 7;
  weak.image_id2 = 8;
  weak.num_inliers = 40;  // below tau: no edge, still an anchor candidate
  graph.attempts.push_back(weak);
  std::vector<uint8_t> registered(10, 1);
  registered[2] = registered[3] = registered[7] = 0;
  const std::vector<Chunk> chunks = PlanRescueChunks(images, graph, registered, 2, 95, 20);
  REQUIRE(chunks.size() == 2);
  REQUIRE(chunks[0].chunk_id == 20);
  REQUIRE(chunks[0].core_images == std::vector<image_t>{2, 3});
  // Rank 0 anchors of 2 and 3 (1 and 4), then rank 1 (5 for 2; 3's second is GPS-nearest 5, taken).
  REQUIRE(chunks[0].members == std::vector<image_t>{2, 3, 1, 4, 5});
  REQUIRE(chunks[1].chunk_id == 21);
  REQUIRE(chunks[1].core_images == std::vector<image_t>{7});
  REQUIRE(chunks[1].members == std::vector<image_t>{7, 6, 8});  // edge, then the weak pair
  // Without GPS an image with no edge and no pair has no anchor: left out.
  std::vector<ImageInfo> no_gps = infos;
  for (ImageInfo& info : no_gps) info.gps.reset();
  registered.assign(10, 1);
  registered[9] = 0;
  REQUIRE(PlanRescueChunks(ImageCollection::FromImages(no_gps, {"f"}), graph, registered, 2, 95, 0).empty());
  REQUIRE(PlanRescueChunks(images, graph, registered, 2, 95, 0).front().members == std::vector<image_t>{9, 8, 7});
  registered.assign(10, 1);
  registered[2] = registered[3] = registered[7] = 0;
  // Context: the anchors' registered neighbours by edge weight (4's 3 is lost; 1's 2 too), within
  // the budget.
  edge(4, 9, 250);
  edge(1, 0, 600);
  edge(5, 6, 80);
  REQUIRE(PlanRescueChunks(images, graph, registered, 2, 95, 20, 2).front().members ==
          std::vector<image_t>{2, 3, 1, 4, 5, 0, 9});
  REQUIRE(PlanRescueChunks(images, graph, registered, 2, 95, 20, 1).front().members ==
          std::vector<image_t>{2, 3, 1, 4, 5, 0});
  REQUIRE(PlanRescueChunks(images, graph, registered, 2, 6, 20, 8).front().members ==
          std::vector<image_t>{2, 3, 1, 4, 5, 0});
  REQUIRE(PlanRescueChunks(images, graph, registered, 2, 95, 20, 8).front().members ==
          std::vector<image_t>{2, 3, 1, 4, 5, 0, 9, 6});
  REQUIRE_THROWS_WITH(PlanRescueChunks(images, graph, registered, 2, 95, 20, -1), Catch::Contains("context"));
}
