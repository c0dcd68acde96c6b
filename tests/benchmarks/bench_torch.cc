// Per-chunk time of TorchScriptBackbone::Predict (image reading and preprocessing included):
//   g3ar_bench_torch MODEL DATASET VIEWS [REPEATS]
// prints the median and the minimum over REPEATS runs (after one warm-up run).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "g3ar/torch/torchscript_backbone.h"

using namespace g3ar;

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: g3ar_bench_torch MODEL DATASET VIEWS [REPEATS]\n");
    return 2;
  }
  TorchScriptBackboneOptions options;
  options.model_path = argv[1];
  const ImageCollection images = ImageCollection::FromDataset(argv[2]);
  const int views = std::stoi(argv[3]), repeats = argc > 4 ? std::stoi(argv[4]) : 5;
  Chunk chunk;
  chunk.chunk_id = 0;
  for (int k = 0; k < views && k < static_cast<int>(images.NumImages()); ++k) chunk.members.push_back(k);
  chunk.core_images = chunk.members;
  TorchScriptBackbone backbone(options);
  backbone.Predict(images, chunk);  // warm-up
  std::vector<double> seconds;
  for (int r = 0; r < repeats; ++r) {
    const auto start = std::chrono::steady_clock::now();
    const ChunkPrediction prediction = backbone.Predict(images, chunk);
    seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  std::sort(seconds.begin(), seconds.end());
  std::printf("cpp %d views: median %.4f s, min %.4f s per chunk\n", static_cast<int>(chunk.members.size()),
              seconds[seconds.size() / 2], seconds.front());
  return 0;
}
