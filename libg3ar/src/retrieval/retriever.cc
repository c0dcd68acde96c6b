#include "g3ar/retrieval/retriever.h"

#include <algorithm>
#include <cmath>
#include <numeric>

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

}  // namespace

Eigen::MatrixXd StandardizePerFlight(const ImageCollection& images, const Eigen::MatrixXd& similarity,
                                     int exclude_temporal_window) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(static_cast<size_t>(similarity.rows()) == n && static_cast<size_t>(similarity.cols()) == n,
                 "similarity is {}x{} for {} images", similarity.rows(), similarity.cols(), n);
  Eigen::MatrixXd out = Eigen::MatrixXd::Constant(n, n, NAN);
  const size_t flights = images.NumSequences();
  for (size_t i = 0; i < n; ++i) {
    std::vector<double> sum(flights, 0.0), sum2(flights, 0.0);
    std::vector<size_t> count(flights, 0);
    const auto eligible = [&](size_t j) {
      return j != i && std::isfinite(similarity(i, j)) &&
             !TemporallyExcluded(images.Image(i), images.Image(j), exclude_temporal_window);
    };
    for (size_t j = 0; j < n; ++j) {
      if (!eligible(j)) continue;
      const sequence_t s = images.Image(j).sequence_id;
      sum[s] += similarity(i, j);
      sum2[s] += similarity(i, j) * similarity(i, j);
      ++count[s];
    }
    for (size_t j = 0; j < n; ++j) {
      if (!eligible(j)) continue;
      const sequence_t s = images.Image(j).sequence_id;
      if (count[s] < 3) continue;  // too few to standardise: left out
      const double mean = sum[s] / count[s];
      const double sd = std::sqrt(std::max(0.0, sum2[s] / count[s] - mean * mean));
      out(i, j) = sd > 1e-12 ? (similarity(i, j) - mean) / sd : 0.0;
    }
  }
  return out;
}

std::vector<std::vector<ScoredImage>> TopKByScore(const ImageCollection& images,
                                                  const Eigen::MatrixXd& similarity, int top_k,
                                                  int exclude_temporal_window) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(static_cast<size_t>(similarity.rows()) == n && static_cast<size_t>(similarity.cols()) == n,
                 "similarity is {}x{} for {} images", similarity.rows(), similarity.cols(), n);
  std::vector<std::vector<ScoredImage>> result(n);
  for (size_t i = 0; i < n; ++i) {
    std::vector<ScoredImage> row;
    for (size_t j = 0; j < n; ++j) {
      if (i == j || !std::isfinite(similarity(i, j))) continue;
      if (TemporallyExcluded(images.Image(i), images.Image(j), exclude_temporal_window)) continue;
      row.push_back({static_cast<image_t>(j), similarity(i, j)});
    }
    const size_t keep = std::min<size_t>(row.size(), std::max(0, top_k));
    std::partial_sort(row.begin(), row.begin() + keep, row.end(), [](const ScoredImage& a, const ScoredImage& b) {
      return a.score != b.score ? a.score > b.score : a.image_id < b.image_id;
    });
    row.resize(keep);
    result[i] = std::move(row);
  }
  return result;
}

void GpsRetrieverOptions::Check() const {
  G3AR_CHECK_ARG(max_distance >= 0, "GpsRetrieverOptions.max_distance must be >= 0, got {}",
                 max_distance);
}

GpsRetriever::GpsRetriever(const GpsRetrieverOptions& options) : options_(options) { options_.Check(); }

std::vector<std::vector<ScoredImage>> GpsRetriever::Retrieve(const ImageCollection& images, int top_k,
                                                             int exclude_temporal_window) const {
  const size_t n = images.NumImages();
  std::vector<Eigen::Vector3d> enu(n, Eigen::Vector3d::Constant(NAN));
  std::optional<EnuFrame> frame;
  for (size_t i = 0; i < n; ++i) {
    const auto& gps = images.Image(i).gps;
    if (!gps) continue;
    if (!frame) frame.emplace(Eigen::Vector3d(gps->latitude, gps->longitude, gps->altitude));
    enu[i] = frame->EnuFromGeodetic(Eigen::Vector3d(gps->latitude, gps->longitude, gps->altitude));
  }
  Eigen::MatrixXd similarity = Eigen::MatrixXd::Constant(n, n, NAN);
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = 0; j < n; ++j) {
      if (!enu[i].allFinite() || !enu[j].allFinite()) continue;
      const double distance = (enu[i] - enu[j]).head<2>().norm();
      if (options_.max_distance > 0 && distance > options_.max_distance) continue;
      similarity(i, j) = -distance;
    }
  }
  return TopKByScore(images, similarity, top_k, exclude_temporal_window);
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
  Eigen::MatrixXd vlad = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(words) * dim, n);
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
    if (norm > 0) vlad.col(i) = v / norm;
  });
  Eigen::MatrixXd similarity = vlad.transpose() * vlad;
  if (options_.standardize_per_flight && images.NumSequences() > 1) {
    similarity = StandardizePerFlight(images, similarity, exclude_temporal_window);
  }
  return TopKByScore(images, similarity, top_k, exclude_temporal_window);
}

}  // namespace g3ar
