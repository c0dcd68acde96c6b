#include "g3ar/retrieval/retriever.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <utility>

#include <opencv2/core.hpp>

#include "g3ar/core/error.h"
#include "g3ar/core/geodesy.h"
#include "g3ar/core/threading.h"
#include "g3ar/core/random.h"

namespace g3ar {

namespace {

bool TemporallyExcluded(const ImageInfo& a, const ImageInfo& b, int window) {
  return window > 0 && a.sequence_id == b.sequence_id && a.has_frame && b.has_frame &&
         std::abs(a.frame - b.frame) <= window;
}

// A static 2-D k-d tree over the horizontal ENU positions of the images that have one: the k
// nearest eligible images of a query, exactly as a sort of every distance would give them
// (distance, then id, ascending), in O(log N) per query for spread points.
class KdTree2 {
 public:
  KdTree2(const std::vector<Eigen::Vector3d>& enu, std::vector<uint32_t> ids) : order_(std::move(ids)) {
    points_.reserve(enu.size());
    for (const Eigen::Vector3d& p : enu) points_.push_back(p.head<2>());
    Build(0, static_cast<uint32_t>(order_.size()), 0);
  }

  template <typename Eligible>
  std::vector<ScoredImage> Nearest(const std::vector<Eigen::Vector3d>& enu, uint32_t query, size_t k,
                                   double max_distance, const Eligible& eligible) const {
    // A max-heap of the best k so far (worst on top) by (distance, id).
    std::vector<std::pair<double, uint32_t>> heap;
    heap.reserve(k + 1);
    const Eigen::Vector2d q = points_[query];
    Search(0, static_cast<uint32_t>(order_.size()), 0, enu, query, q, k, max_distance, eligible, &heap);
    std::sort(heap.begin(), heap.end());
    std::vector<ScoredImage> out;
    out.reserve(heap.size());
    for (const auto& [distance, j] : heap) out.push_back({j, -distance});
    return out;
  }

 private:
  void Build(uint32_t begin, uint32_t end, int depth) {
    if (end - begin <= 1) return;
    const uint32_t mid = begin + (end - begin) / 2;
    const int axis = depth % 2;
    std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                     [&](uint32_t a, uint32_t b) { return points_[a][axis] < points_[b][axis]; });
    Build(begin, mid, depth + 1);
    Build(mid + 1, end, depth + 1);
  }

  template <typename Eligible>
  void Search(uint32_t begin, uint32_t end, int depth, const std::vector<Eigen::Vector3d>& enu, uint32_t query,
              const Eigen::Vector2d& q, size_t k, double max_distance, const Eligible& eligible,
              std::vector<std::pair<double, uint32_t>>* heap) const {
    if (begin >= end) return;
    const uint32_t mid = begin + (end - begin) / 2;
    const uint32_t j = order_[mid];
    // The distance as the dense search computed it (Eigen's norm of the horizontal difference).
    const double distance = (enu[query] - enu[j]).head<2>().norm();
    if ((max_distance <= 0 || distance <= max_distance) && eligible(j)) {
      const std::pair<double, uint32_t> entry(distance, j);
      if (heap->size() < k) {
        heap->push_back(entry);
        std::push_heap(heap->begin(), heap->end());
      } else if (entry < heap->front()) {
        std::pop_heap(heap->begin(), heap->end());
        heap->back() = entry;
        std::push_heap(heap->begin(), heap->end());
      }
    }
    const int axis = depth % 2;
    const double offset = q[axis] - points_[j][axis];
    const bool left_first = offset < 0;
    const auto visit = [&](bool left) {
      if (left) {
        Search(begin, mid, depth + 1, enu, query, q, k, max_distance, eligible, heap);
      } else {
        Search(mid + 1, end, depth + 1, enu, query, q, k, max_distance, eligible, heap);
      }
    };
    visit(left_first);
    // The far side lies at least |offset| away (a margin for the rounding of the distances): it
    // can only hold a better point when the heap is not full or |offset| is within its worst.
    const double bound = std::abs(offset) * (1 - 1e-12);
    if (max_distance > 0 && bound > max_distance) return;
    if (heap->size() < k || bound <= heap->front().first) visit(!left_first);
  }

  std::vector<Eigen::Vector2d> points_;  // by image id (unlocated images: unused)
  std::vector<uint32_t> order_;          // node at the middle of [begin, end) splits on depth % 2
};

// Best first: the higher score, then the smaller id.
bool BetterScore(const ScoredImage& a, const ScoredImage& b) {
  return a.score != b.score ? a.score > b.score : a.image_id < b.image_id;
}

}  // namespace

void StandardizeRowsPerFlight(const ImageCollection& images, Eigen::Ref<Eigen::MatrixXd> rows, size_t first_row,
                              int exclude_temporal_window) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(static_cast<size_t>(rows.cols()) == n && first_row + static_cast<size_t>(rows.rows()) <= n,
                 "similarity rows {}..{} of {} columns for {} images", first_row, first_row + rows.rows(), rows.cols(),
                 n);
  const size_t flights = images.NumSequences();
  ParallelFor(static_cast<size_t>(rows.rows()), -1, [&](size_t r) {
    const size_t i = first_row + r;
    auto row = rows.row(static_cast<Eigen::Index>(r));
    std::vector<double> sum(flights, 0.0), sum2(flights, 0.0);
    std::vector<size_t> count(flights, 0);
    const auto eligible = [&](size_t j) {
      return j != i && std::isfinite(row(j)) &&
             !TemporallyExcluded(images.Image(i), images.Image(j), exclude_temporal_window);
    };
    for (size_t j = 0; j < n; ++j) {
      if (!eligible(j)) continue;
      const sequence_t s = images.Image(j).sequence_id;
      sum[s] += row(j);
      sum2[s] += row(j) * row(j);
      ++count[s];
    }
    for (size_t j = 0; j < n; ++j) {
      const sequence_t s = images.Image(j).sequence_id;
      if (!eligible(j) || count[s] < 3) {  // excluded, or too few to standardise: left out
        row(j) = NAN;
        continue;
      }
      const double mean = sum[s] / count[s];
      const double sd = std::sqrt(std::max(0.0, sum2[s] / count[s] - mean * mean));
      row(j) = sd > 1e-12 ? (row(j) - mean) / sd : 0.0;
    }
  });
}

void TopKOfRows(const ImageCollection& images, const Eigen::Ref<const Eigen::MatrixXd>& rows, size_t first_row,
                int top_k, int exclude_temporal_window, std::vector<std::vector<ScoredImage>>* result) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(static_cast<size_t>(rows.cols()) == n && first_row + static_cast<size_t>(rows.rows()) <= n,
                 "similarity rows {}..{} of {} columns for {} images", first_row, first_row + rows.rows(), rows.cols(),
                 n);
  result->resize(n);
  ParallelFor(static_cast<size_t>(rows.rows()), -1, [&](size_t r) {
    const size_t i = first_row + r;
    std::vector<ScoredImage> row;
    for (size_t j = 0; j < n; ++j) {
      const double score = rows(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(j));
      if (i == j || !std::isfinite(score)) continue;
      if (TemporallyExcluded(images.Image(i), images.Image(j), exclude_temporal_window)) continue;
      row.push_back({static_cast<image_t>(j), score});
    }
    const size_t keep = std::min<size_t>(row.size(), std::max(0, top_k));
    std::partial_sort(row.begin(), row.begin() + keep, row.end(), BetterScore);
    // A copy of the k kept (the candidates' buffer would keep room for N).
    (*result)[i].assign(row.begin(), row.begin() + static_cast<std::ptrdiff_t>(keep));
  });
}

Eigen::MatrixXd StandardizePerFlight(const ImageCollection& images, const Eigen::MatrixXd& similarity,
                                     int exclude_temporal_window) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(static_cast<size_t>(similarity.rows()) == n && static_cast<size_t>(similarity.cols()) == n,
                 "similarity is {}x{} for {} images", similarity.rows(), similarity.cols(), n);
  Eigen::MatrixXd out = similarity;
  StandardizeRowsPerFlight(images, out, 0, exclude_temporal_window);
  return out;
}

std::vector<std::vector<ScoredImage>> TopKByScore(const ImageCollection& images,
                                                  const Eigen::MatrixXd& similarity, int top_k,
                                                  int exclude_temporal_window) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(static_cast<size_t>(similarity.rows()) == n && static_cast<size_t>(similarity.cols()) == n,
                 "similarity is {}x{} for {} images", similarity.rows(), similarity.cols(), n);
  std::vector<std::vector<ScoredImage>> result(n);
  TopKOfRows(images, similarity, 0, top_k, exclude_temporal_window, &result);
  return result;
}

std::vector<std::vector<ScoredImage>> TopKByCosine(const ImageCollection& images, const Eigen::MatrixXf& descriptors,
                                                   int top_k, int exclude_temporal_window,
                                                   bool standardize_per_flight) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(static_cast<size_t>(descriptors.cols()) == n, "{} descriptors for {} images", descriptors.cols(), n);
  G3AR_CHECK_ARG(descriptors.allFinite(), "retrieval descriptors hold NaN or infinite values");
  std::vector<uint8_t> present(n, 0);
  for (size_t i = 0; i < n; ++i) present[i] = descriptors.col(static_cast<Eigen::Index>(i)).squaredNorm() > 0;
  if (n == 0) return {};
  const bool standardize = standardize_per_flight && images.NumSequences() > 1;
  // Rows per block: ~32 MiB of doubles (at least one row).
  const size_t block = std::clamp<size_t>((size_t{32} << 20) / (sizeof(double) * std::max<size_t>(n, 1)), 1, n);
  std::vector<std::vector<ScoredImage>> result(n);
  Eigen::MatrixXd rows;
  for (size_t first = 0; first < n; first += block) {
    const Eigen::Index count = static_cast<Eigen::Index>(std::min(block, n - first));
    rows = (descriptors.middleCols(static_cast<Eigen::Index>(first), count).transpose() * descriptors).cast<double>();
    for (Eigen::Index r = 0; r < count; ++r) {
      for (size_t j = 0; j < n; ++j) {
        if (!present[first + static_cast<size_t>(r)] || !present[j]) rows(r, static_cast<Eigen::Index>(j)) = NAN;
      }
    }
    if (standardize) StandardizeRowsPerFlight(images, rows, first, exclude_temporal_window);
    TopKOfRows(images, rows, first, top_k, exclude_temporal_window, &result);
  }
  return result;
}

void GpsRetrieverOptions::Check() const {
  G3AR_CHECK_ARG(max_distance >= 0, "GpsRetrieverOptions.max_distance must be >= 0, got {}",
                 max_distance);
}

GpsRetriever::GpsRetriever(const GpsRetrieverOptions& options) : options_(options) { options_.Check(); }

std::vector<Eigen::Vector3d> LocalEnuPositions(const ImageCollection& images) {
  const size_t n = images.NumImages();
  std::vector<Eigen::Vector3d> enu(n, Eigen::Vector3d::Constant(NAN));
  std::optional<EnuFrame> frame;
  for (size_t i = 0; i < n; ++i) {
    const auto& gps = images.Image(i).gps;
    if (!gps) continue;
    if (!frame) frame.emplace(Eigen::Vector3d(gps->latitude, gps->longitude, gps->altitude));
    enu[i] = frame->EnuFromGeodetic(Eigen::Vector3d(gps->latitude, gps->longitude, gps->altitude));
  }
  return enu;
}

std::vector<std::vector<ScoredImage>> GpsRetriever::Retrieve(const ImageCollection& images, int top_k,
                                                             int exclude_temporal_window) const {
  const size_t n = images.NumImages();
  const std::vector<Eigen::Vector3d> enu = LocalEnuPositions(images);
  std::vector<uint32_t> located;
  for (size_t i = 0; i < n; ++i) {
    if (enu[i].allFinite()) located.push_back(static_cast<uint32_t>(i));
  }
  const KdTree2 tree(enu, located);
  std::vector<std::vector<ScoredImage>> result(n);
  if (top_k <= 0) return result;
  ParallelFor(located.size(), -1, [&](size_t q) {
    const uint32_t i = located[q];
    result[i] = tree.Nearest(enu, i, static_cast<size_t>(top_k), options_.max_distance, [&](uint32_t j) {
      return j != i && !TemporallyExcluded(images.Image(i), images.Image(j), exclude_temporal_window);
    });
  });
  return result;
}

void VladOptions::Check() const {
  G3AR_CHECK_ARG(vocabulary_size >= 2, "VladOptions.vocabulary_size must be >= 2, got {}", vocabulary_size);
  G3AR_CHECK_ARG(descriptors_per_image >= 1, "VladOptions.descriptors_per_image must be >= 1, got {}",
                 descriptors_per_image);
  G3AR_CHECK_ARG(kmeans_iterations >= 1, "VladOptions.kmeans_iterations must be >= 1, got {}", kmeans_iterations);
}

VladRetriever::VladRetriever(const FeatureStore& store, const VladOptions& options)
    : store_(store), options_(options) {
  options_.Check();
}

std::vector<std::vector<ScoredImage>> VladRetriever::Retrieve(const ImageCollection& images, int top_k,
                                                              int exclude_temporal_window) const {
  const size_t n = images.NumImages();
  // Features are streamed from the store twice (a vocabulary sample, then the VLAD vectors), in
  // batches, so a survey of thousands of images never holds all its descriptors.
  constexpr size_t kBatch = 64;
  std::vector<ImageFeatures> batch;
  const auto load_batch = [&](size_t begin) {
    batch.assign(std::min(kBatch, n - begin), ImageFeatures());
    ParallelFor(batch.size(), -1, [&](size_t k) { batch[k] = store_.Get(images, static_cast<image_t>(begin + k)); });
  };
  int dim = 0;
  std::vector<int> image_dim(n, 0);
  // Vocabulary: k-means on a deterministic sample of every image's descriptors (in image order).
  SeededRandom rng(options_.seed + 1);
  std::vector<float> sample;
  std::vector<std::pair<size_t, int>> sample_rows;  // (start in `sample`, descriptor size)
  for (size_t begin = 0; begin < n; begin += kBatch) {
    load_batch(begin);
    for (size_t k = 0; k < batch.size(); ++k) {
      const ImageFeatures& f = batch[k];
      image_dim[begin + k] = static_cast<int>(f.descriptors.cols());
      dim = std::max(dim, image_dim[begin + k]);
      for (int d = 0; d < options_.descriptors_per_image && f.size() > 0; ++d) {
        const Eigen::Index r = static_cast<Eigen::Index>(rng.Index(f.size()));
        sample_rows.emplace_back(sample.size(), image_dim[begin + k]);
        sample.insert(sample.end(), f.descriptors.row(r).data(), f.descriptors.row(r).data() + f.descriptors.cols());
      }
    }
  }
  batch.clear();
  G3AR_CHECK_ARG(dim > 0, "VLAD retrieval: no image has features");
  // Only descriptors of the common size enter the vocabulary.
  std::vector<float> kept;
  int rows = 0;
  for (const auto& [start, size] : sample_rows) {
    if (size != dim) continue;
    kept.insert(kept.end(), sample.begin() + static_cast<std::ptrdiff_t>(start),
                sample.begin() + static_cast<std::ptrdiff_t>(start + size));
    ++rows;
  }
  sample = std::move(kept);
  const int words = std::min(options_.vocabulary_size, std::max(2, rows / 4));
  G3AR_CHECK_ARG(rows >= words, "VLAD retrieval: {} descriptors are too few for a vocabulary", rows);
  cv::Mat data(rows, dim, CV_32F, sample.data());
  cv::Mat labels, centers;
  cv::setRNGSeed(static_cast<int>(options_.seed));
  cv::kmeans(data, words, labels, cv::TermCriteria(cv::TermCriteria::COUNT, options_.kmeans_iterations, 0), 1,
             cv::KMEANS_PP_CENTERS, centers);
  Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> vocabulary(
      centers.ptr<float>(), words, dim);
  // VLAD per image.
  // In floats (32 KiB an image at 64 words of 128 values): the survey's only O(N) block.
  Eigen::MatrixXf vlad = Eigen::MatrixXf::Zero(static_cast<Eigen::Index>(words) * dim, n);
  ParallelFor(n, -1, [&](size_t i) {
    if (image_dim[i] != dim) return;
    const ImageFeatures f = store_.Get(images, static_cast<image_t>(i));
    if (f.size() == 0) return;
    Eigen::MatrixXf residuals = Eigen::MatrixXf::Zero(dim, words);
    const Eigen::MatrixXf similarity = vocabulary * f.descriptors.transpose();  // words x N
    for (Eigen::Index k = 0; k < similarity.cols(); ++k) {
      Eigen::Index word = 0;
      similarity.col(k).maxCoeff(&word);  // unit descriptors: nearest = most similar (approximately)
      residuals.col(word) += f.descriptors.row(k).transpose() - vocabulary.row(word).transpose();
    }
    for (int w = 0; w < words; ++w) {
      const float norm = residuals.col(w).norm();
      if (norm > 0) residuals.col(w) /= norm;  // intra-normalisation
    }
    Eigen::VectorXd v = Eigen::Map<Eigen::VectorXf>(residuals.data(), residuals.size()).cast<double>();
    v = v.array().sign() * v.array().abs().sqrt();
    const double norm = v.norm();
    if (norm > 0) vlad.col(i) = (v / norm).cast<float>();
  });
  return TopKByCosine(images, vlad, top_k, exclude_temporal_window, options_.standardize_per_flight);
}

}  // namespace g3ar
