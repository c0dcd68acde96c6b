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

// Each image's GPS position in the ENU frame of the first image that has one (metres; NaN for an
// image without GPS).
std::vector<Eigen::Vector3d> LocalEnuPositions(const ImageCollection& images);

// Nearest neighbours by horizontal GPS distance (score = -distance). Images without GPS get no
// neighbours. A 2-D k-d tree answers each query: memory O(N k), time O(N log N) for a survey.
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

// VLAD with intra-normalisation, signed square root and L2 normalisation; cosine similarity
// (TopKByCosine: the vectors in floats, words x dim x N; the similarities a block of rows at a time).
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

// The same two steps on rows first_row .. first_row + rows.rows() - 1 of an N-column similarity
// matrix (the dense functions above are these on every row): the blocks of a survey too large for
// N x N. StandardizeRowsPerFlight works in place; TopKOfRows writes (*result)[first_row + r].
void StandardizeRowsPerFlight(const ImageCollection& images, Eigen::Ref<Eigen::MatrixXd> rows, size_t first_row,
                              int exclude_temporal_window);
void TopKOfRows(const ImageCollection& images, const Eigen::Ref<const Eigen::MatrixXd>& rows, size_t first_row,
                int top_k, int exclude_temporal_window, std::vector<std::vector<ScoredImage>>* result);

// Top-k by cosine similarity between the columns of `descriptors` (dim x N, unit or zero columns;
// a zero column, an image without a descriptor, gets no neighbours and is no one's), standardised
// per flight when asked and there are several: the same lists as TopKByScore over the dense
// product, computed a block of rows at a time (at most ~32 MiB of similarities), so memory is
// O(N dim + N k), never N x N.
std::vector<std::vector<ScoredImage>> TopKByCosine(const ImageCollection& images, const Eigen::MatrixXf& descriptors,
                                                   int top_k, int exclude_temporal_window,
                                                   bool standardize_per_flight);

}  // namespace g3ar
