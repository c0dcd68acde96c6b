#include "g3ar/graph/graph_executor.h"

#include <algorithm>
#include <list>
#include <memory>
#include <mutex>
#include <numeric>
#include <unordered_map>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace {

// The features of the images being verified, loaded from the store on demand and kept while they
// fit the budget (least recently used leave first): a survey of thousands of images does not hold
// all its descriptors at once.
class FeatureCache {
 public:
  FeatureCache(const FeatureStore& store, const ImageCollection& images, size_t budget_bytes)
      : store_(store), images_(images), budget_(budget_bytes) {}

  std::shared_ptr<const ImageFeatures> Get(image_t image_id) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto it = entries_.find(image_id);
      if (it != entries_.end()) {
        recent_.splice(recent_.begin(), recent_, it->second.second);
        return it->second.first;
      }
    }
    auto features = std::make_shared<const ImageFeatures>(store_.Get(images_, image_id));
    const size_t bytes = Bytes(*features);
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = entries_.find(image_id);
    if (it != entries_.end()) return it->second.first;  // another thread loaded it meanwhile
    recent_.push_front(image_id);
    entries_.emplace(image_id, std::make_pair(features, recent_.begin()));
    bytes_ += bytes;
    while (bytes_ > budget_ && recent_.size() > 1) {
      const image_t oldest = recent_.back();
      bytes_ -= Bytes(*entries_.at(oldest).first);
      entries_.erase(oldest);
      recent_.pop_back();
    }
    return features;
  }

 private:
  static size_t Bytes(const ImageFeatures& f) {
    return sizeof(float) * static_cast<size_t>(f.keypoints.size() + f.scales.size() + f.descriptors.size());
  }

  const FeatureStore& store_;
  const ImageCollection& images_;
  const size_t budget_;
  std::mutex mutex_;
  std::list<image_t> recent_;
  std::unordered_map<image_t, std::pair<std::shared_ptr<const ImageFeatures>, std::list<image_t>::iterator>> entries_;
  size_t bytes_ = 0;
};

void CheckTasks(const GraphTasks& tasks) {
  G3AR_CHECK_ARG(tasks.images != nullptr && tasks.store != nullptr && tasks.matcher != nullptr,
                 "graph tasks need the images, a feature store and a matcher");
}

}  // namespace

std::vector<std::vector<ScoredImage>> GraphExecutor::Retrieve(const GraphTasks& tasks, const Retriever& retriever,
                                                              int top_k, int exclude_temporal_window) {
  CheckTasks(tasks);
  return retriever.Retrieve(*tasks.images, top_k, exclude_temporal_window);
}

std::vector<size_t> PairKeyOrder(const std::vector<CandidatePair>& pairs) {
  std::vector<size_t> order(pairs.size());
  std::iota(order.begin(), order.end(), 0);
  const auto key = [&](size_t k) { return PairKey(std::min(pairs[k].image_id1, pairs[k].image_id2),
                                                  std::max(pairs[k].image_id1, pairs[k].image_id2)); };
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return key(a) < key(b); });
  return order;
}

struct LocalGraphExecutor::Cache {
  const FeatureStore* store = nullptr;
  std::unique_ptr<FeatureCache> features;
};

LocalGraphExecutor::LocalGraphExecutor() : cache_(std::make_unique<Cache>()) {}
LocalGraphExecutor::~LocalGraphExecutor() = default;

void LocalGraphExecutor::ExtractFeatures(const GraphTasks& tasks) {
  CheckTasks(tasks);
  tasks.store->ExtractAll(*tasks.images, tasks.num_threads);
}

std::vector<VerificationResult> LocalGraphExecutor::Verify(const GraphTasks& tasks, size_t /*round*/,
                                                           const std::vector<CandidatePair>& pairs,
                                                           const std::string& label) {
  CheckTasks(tasks);
  if (!cache_->features || cache_->store != tasks.store) {
    cache_->store = tasks.store;
    cache_->features = std::make_unique<FeatureCache>(*tasks.store, *tasks.images,
                                                      static_cast<size_t>(tasks.feature_memory_mb) << 20);
  }
  for (const CandidatePair& p : pairs) {
    G3AR_CHECK_ARG(p.image_id1 < tasks.images->NumImages() && p.image_id2 < tasks.images->NumImages() &&
                       p.image_id1 != p.image_id2,
                   "pair ({}, {}) is not a pair of two of the {} images", p.image_id1, p.image_id2,
                   tasks.images->NumImages());
  }
  std::vector<VerificationResult> results(pairs.size());
  // Verified in order of the smaller image id, so that the cache holds an image while its pairs
  // are verified; results keep the given order.
  const std::vector<size_t> order = PairKeyOrder(pairs);
  ProgressReporter progress(label, pairs.size());
  FeatureCache& features = *cache_->features;
  ParallelFor(pairs.size(), tasks.num_threads, [&](size_t j) {
    const size_t k = order[j];
    try {
      const std::shared_ptr<const ImageFeatures> a = features.Get(pairs[k].image_id1);
      const std::shared_ptr<const ImageFeatures> b = features.Get(pairs[k].image_id2);
      results[k] = VerifyPair(*a, *b, *tasks.matcher, tasks.verification);
    } catch (const std::exception& error) {
      G3AR_THROW_RUNTIME("verifying {} and {}: {}", tasks.images->Image(pairs[k].image_id1).name,
                         tasks.images->Image(pairs[k].image_id2).name, error.what());
    }
    progress.Advance();
  });
  progress.Finish();
  return results;
}

void ExtractImageFeatures(const GraphTasks& tasks, const std::vector<image_t>& image_ids) {
  CheckTasks(tasks);
  for (image_t id : image_ids) {
    G3AR_CHECK_ARG(id < tasks.images->NumImages(), "image id {} of {} images", id, tasks.images->NumImages());
  }
  ParallelFor(image_ids.size(), tasks.num_threads, [&](size_t k) {
    try {
      tasks.store->Get(*tasks.images, image_ids[k]);
    } catch (const std::exception& error) {
      G3AR_THROW_RUNTIME("features of {}: {}", tasks.images->Image(image_ids[k]).name, error.what());
    }
  });
}

std::vector<VerificationResult> VerifyPairs(const GraphTasks& tasks, const std::vector<CandidatePair>& pairs,
                                            const std::string& label) {
  LocalGraphExecutor local;
  return local.Verify(tasks, 0, pairs, label);
}

std::string EncodeVerifications(const std::vector<CandidatePair>& pairs, const std::vector<VerificationResult>& results) {
  G3AR_CHECK_ARG(pairs.size() == results.size(), "{} results for {} pairs", results.size(), pairs.size());
  BinaryWriter writer;
  writer.Write<uint64_t>(pairs.size());
  for (size_t k = 0; k < pairs.size(); ++k) {
    const VerificationResult& r = results[k];
    writer.Write<uint32_t>(pairs[k].image_id1);
    writer.Write<uint32_t>(pairs[k].image_id2);
    writer.Write<uint32_t>(r.num_matches);
    writer.Write<uint32_t>(r.num_inliers);
    writer.Write<double>(r.coverage1);
    writer.Write<double>(r.coverage2);
    writer.Write<double>(r.weight);
    writer.Write<uint8_t>(r.verified ? 1 : 0);
    writer.Write<uint8_t>(r.guided ? 1 : 0);
    writer.WriteArray(r.F.data(), 9);
    writer.WriteArray(r.H.data(), 9);
    std::vector<uint32_t> flat;
    flat.reserve(2 * r.inliers.size());
    for (const auto& [a, b] : r.inliers) {
      flat.push_back(a);
      flat.push_back(b);
    }
    writer.WriteVector(flat);
  }
  return writer.buffer();
}

std::vector<VerificationResult> DecodeVerifications(const std::string& bytes, const std::vector<CandidatePair>& pairs,
                                                    const std::string& source) {
  BinaryReader reader(bytes, source);
  const uint64_t count = reader.ReadCount("pairs", 8 + 8 + 24 + 2 + 8 + 72 + 72 + 8);
  G3AR_CHECK_ARG(count == pairs.size(), "{}: {} verification results for {} pairs", source, count, pairs.size());
  std::vector<VerificationResult> results(count);
  for (size_t k = 0; k < count; ++k) {
    VerificationResult& r = results[k];
    const image_t first = reader.Read<uint32_t>("image_id1"), second = reader.Read<uint32_t>("image_id2");
    G3AR_CHECK_ARG(first == pairs[k].image_id1 && second == pairs[k].image_id2,
                   "{}: result {} is for pair ({}, {}), expected ({}, {})", source, k, first, second,
                   pairs[k].image_id1, pairs[k].image_id2);
    r.num_matches = reader.Read<uint32_t>("num_matches");
    r.num_inliers = reader.Read<uint32_t>("num_inliers");
    r.coverage1 = reader.Read<double>("coverage1");
    r.coverage2 = reader.Read<double>("coverage2");
    r.weight = reader.Read<double>("weight");
    r.verified = reader.Read<uint8_t>("verified") != 0;
    r.guided = reader.Read<uint8_t>("guided") != 0;
    reader.ReadArrayInto(r.F.data(), 9, "F");
    reader.ReadArrayInto(r.H.data(), 9, "H");
    const std::vector<uint32_t> flat = reader.ReadVector<uint32_t>("inliers");
    G3AR_CHECK_ARG(flat.size() % 2 == 0 && flat.size() / 2 == r.num_inliers, "{}: pair ({}, {}): {} inlier values for {} "
                   "inliers", source, first, second, flat.size(), r.num_inliers);
    r.inliers.reserve(r.num_inliers);
    for (size_t i = 0; i < flat.size(); i += 2) r.inliers.emplace_back(flat[i], flat[i + 1]);
  }
  reader.ExpectEnd();
  return results;
}

}  // namespace g3ar
