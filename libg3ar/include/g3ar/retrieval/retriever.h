// Retrieval (docs/graph.md, "Retrieval"): for each image, the most similar other images, best
// first, excluding the image itself and its temporal neighbours (same flight, within
// `exclude_temporal_window` frames, when the flight's frame order is known). Two retrievers need
// no weights: GPS neighbours in a local ENU frame, and VLAD over local features with a
// vocabulary learned from the collection.
#pragma once

#include <vector>

#include "g3ar/core/image_collection.h"
#include "g3ar/features/feature_store.h"

namespace g3ar {

struct ScoredImage {
  image_t image_id = kInvalidImageId;
  double score = 0;  // higher is more similar
};

class Retriever {
 public:
  virtual ~Retriever() = default;
  virtual std::vector<std::vector<ScoredImage>> Retrieve(const ImageCollection& images, int top_k,
                                                         int exclude_temporal_window) const = 0;
};

struct GpsRetrieverOptions {
  double max_distance = 0;  // metres, horizontal; 0 = no limit (k nearest only)
  void Check() const;
};

// Nearest neighbours by horizontal GPS distance (score = -distance). Images without GPS get no
// neighbours.
class GpsRetriever : public Retriever {
 public:
  explicit GpsRetriever(const GpsRetrieverOptions& options = {});
  std::vector<std::vector<ScoredImage>> Retrieve(const ImageCollection& images, int top_k,
                                                 int exclude_temporal_window) const override;

 private:
  GpsRetrieverOptions options_;
};

struct VladOptions {
  int vocabulary_size = 64;         // visual words (k-means centres; fewer on few descriptors)
  int descriptors_per_image = 300;  // sampled per image to learn the vocabulary
  int kmeans_iterations = 15;       // k-means iterations learning the vocabulary
  uint64_t seed = 0;                // seeds the descriptor sample and k-means
  // With several flights, each image's similarities to the images of each flight are
  // standardised (z-scores over that flight): views of one flight look alike to a global
  // descriptor (same altitude, tilt, light), which would otherwise crowd out the other flights'
  // views of the same ground.
  bool standardize_per_flight = true;
  void Check() const;
};

// VLAD with intra-normalisation, signed square root and L2 normalisation; cosine similarity.
class VladRetriever : public Retriever {
 public:
  VladRetriever(const FeatureStore& store, const VladOptions& options = {});
  std::vector<std::vector<ScoredImage>> Retrieve(const ImageCollection& images, int top_k,
                                                 int exclude_temporal_window) const override;

 private:
  const FeatureStore& store_;
  VladOptions options_;
};

// Row i's scores standardised per flight of the candidate j: (s_ij - mean) / sd over the
// candidates of that flight (not i, not temporally excluded); NaN where a flight has fewer than
// three candidates, and for excluded pairs.
Eigen::MatrixXd StandardizePerFlight(const ImageCollection& images, const Eigen::MatrixXd& similarity,
                                     int exclude_temporal_window);

// Top-k of each row of an N x N similarity matrix under the exclusion rule.
std::vector<std::vector<ScoredImage>> TopKByScore(const ImageCollection& images,
                                                  const Eigen::MatrixXd& similarity, int top_k,
                                                  int exclude_temporal_window);

}  // namespace g3ar
