#include "g3ar/graph/graph_shards.h"

#include <algorithm>
#include <map>
#include <numeric>
#include <set>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/stopwatch.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

constexpr char kShardMagic[] = "G3ARSHRD";
constexpr char kRetrievalMagic[] = "G3ARRETR";
constexpr uint32_t kShardVersion = 2;  // 2: verification results carry H
constexpr uint32_t kRetrievalVersion = 1;

// [begin, end) of shard `index` of `count` over `size` items.
std::pair<size_t, size_t> Slice(size_t size, int index, int count) {
  return {size * static_cast<size_t>(index) / static_cast<size_t>(count),
          size * static_cast<size_t>(index + 1) / static_cast<size_t>(count)};
}

struct ShardFile {
  std::string step;
  int index = 0, count = 0;
  std::string body;
};

std::string EncodeShard(const std::string& fingerprint, const ShardFile& file) {
  BinaryWriter writer;
  writer.WriteString(fingerprint);
  writer.WriteString(file.step);
  writer.Write<uint32_t>(static_cast<uint32_t>(file.index));
  writer.Write<uint32_t>(static_cast<uint32_t>(file.count));
  writer.WriteString(file.body);
  return writer.buffer();
}

// The file's body; refuses another fingerprint, step or shard than the name says.
std::string LoadShard(const fs::path& path, const std::string& fingerprint, const std::string& step, int index,
                      int count) {
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kShardMagic, kShardVersion, &version);
  BinaryReader reader(payload, path.string());
  const std::string stored = reader.ReadString("fingerprint");
  G3AR_CHECK_ARG(stored == fingerprint, "{} was written for other options or images than this workspace's graph stage "
                 "now has: remove {} to start the sharded graph again", path.string(), path.parent_path().string());
  const std::string stored_step = reader.ReadString("step");
  const auto stored_index = static_cast<int>(reader.Read<uint32_t>("index"));
  const auto stored_count = static_cast<int>(reader.Read<uint32_t>("count"));
  G3AR_CHECK_ARG(stored_step == step && stored_index == index && stored_count == count,
                 "{} holds step {} shard {}/{}, not what its name says", path.string(), stored_step, stored_index,
                 stored_count);
  std::string body = reader.ReadString("body");
  reader.ExpectEnd();
  return body;
}

}  // namespace

GraphShard ParseGraphShard(const std::string& text) {
  const size_t slash = text.find('/');
  GraphShard shard;
  bool ok = slash != std::string::npos && slash > 0 && slash + 1 < text.size() &&
            text.find_first_not_of("0123456789/") == std::string::npos && text.find('/', slash + 1) == std::string::npos;
  if (ok) {
    try {
      shard.index = std::stoi(text.substr(0, slash));
      shard.count = std::stoi(text.substr(slash + 1));
    } catch (const std::exception&) {
      ok = false;
    }
  }
  G3AR_CHECK_ARG(ok && shard.count >= 1 && shard.index >= 0 && shard.index < shard.count,
                 "shard '{}': expected I/N with 0 <= I < N, e.g. 0/4", text);
  return shard;
}

struct ShardedGraphExecutor::StepFiles {
  int count = 0;            // N of the files present (0: none)
  std::set<int> present;    // their indices
  bool Complete() const { return count > 0 && static_cast<int>(present.size()) == count; }
  std::vector<int> Missing() const {
    std::vector<int> missing;
    for (int i = 0; i < count; ++i) {
      if (!present.count(i)) missing.push_back(i);
    }
    return missing;
  }
};

ShardedGraphExecutor::ShardedGraphExecutor(fs::path folder, std::string fingerprint, std::optional<GraphShard> shard)
    : folder_(std::move(folder)), fingerprint_(std::move(fingerprint)), shard_(shard) {
  if (shard_) G3AR_CHECK_ARG(shard_->count >= 1 && shard_->index >= 0 && shard_->index < shard_->count,
                             "shard {}/{}: expected 0 <= I < N", shard_->index, shard_->count);
}

fs::path ShardedGraphExecutor::ShardPath(const std::string& step, int index, int count) const {
  return folder_ / fmt::format("{}.{}-of-{}.g3s", step, index, count);
}

ShardedGraphExecutor::StepFiles ShardedGraphExecutor::Scan(const std::string& step) const {
  StepFiles files;
  if (!fs::is_directory(folder_)) return files;
  std::map<int, std::vector<std::string>> by_count;
  for (const fs::directory_entry& entry : fs::directory_iterator(folder_)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind(step + ".", 0) != 0 || entry.path().extension() != ".g3s") continue;
    const std::string middle = name.substr(step.size() + 1, name.size() - step.size() - 1 - 4);  // I-of-N
    int index = -1, count = -1;
    if (std::sscanf(middle.c_str(), "%d-of-%d", &index, &count) != 2 ||
        fmt::format("{}-of-{}", index, count) != middle || count < 1 || index < 0 || index >= count) {
      continue;  // not a shard file (a temporary file, another tool's)
    }
    by_count[count].push_back(name);
    files.count = count;
    files.present.insert(index);
  }
  if (by_count.size() > 1) {
    std::vector<std::string> sets;
    for (const auto& [count, names] : by_count) sets.push_back(fmt::format("{} of {} shards", names.size(), count));
    G3AR_THROW_ARG("graph step {} in {} has shard files for different shard counts ({}): a shard given twice with "
                   "two counts? Remove the stale ones", step, folder_.string(), fmt::join(sets, ", "));
  }
  return files;
}

void ShardedGraphExecutor::Stop(const std::string& step, const std::string& what, double seconds) const {
  const StepFiles files = Scan(step);
  if (shard_) {
    const std::vector<int> missing = files.Missing();
    throw GraphShardDone(fmt::format(
        "graph step {}: shard {}/{} {}{}; {}", step, shard_->index, shard_->count, what,
        seconds > 0 ? fmt::format(" in {:.1f} s", seconds) : "",
        missing.empty() ? "the step is complete: run `g3ar graph WS --gather`"
                        : fmt::format("shards still missing: {}", fmt::join(missing, ","))));
  }
  if (files.count == 0) {
    throw GraphShardsPending(fmt::format("graph step {} ({}): no shard has run it; run `g3ar graph WS --shard I/N` for "
                                         "I = 0 .. N-1, then gather again", step, what));
  }
  throw GraphShardsPending(fmt::format("graph step {} ({}): {} of {} shards done, missing: {}; run them (`g3ar graph "
                                       "WS --shard I/{}`), then gather again",
                                       step, what, files.present.size(), files.count, fmt::join(files.Missing(), ","),
                                       files.count));
}

void ShardedGraphExecutor::ExtractFeatures(const GraphTasks& tasks) {
  const std::string step = "features";
  const size_t n = tasks.images->NumImages();
  const auto ids_of = [&](int index, int count) {
    const auto [begin, end] = Slice(n, index, count);
    std::vector<uint32_t> ids(end - begin);
    std::iota(ids.begin(), ids.end(), static_cast<uint32_t>(begin));
    return ids;
  };
  const auto check = [&](int index, int count) {
    const fs::path path = ShardPath(step, index, count);
    const std::string body = LoadShard(path, fingerprint_, step, index, count);
    BinaryReader reader(body, path.string());
    G3AR_CHECK_ARG(reader.ReadVector<uint32_t>("image ids") == ids_of(index, count),
                   "{}: other images than shard {}/{} of these {} images", path.string(), index, count, n);
    reader.ExpectEnd();
  };
  const StepFiles files = Scan(step);
  if (files.Complete()) {
    for (int index = 0; index < files.count; ++index) check(index, files.count);
    return;
  }
  if (!shard_) Stop(step, fmt::format("features of {} images", n), 0);
  G3AR_CHECK_ARG(files.count == 0 || files.count == shard_->count,
                 "graph step {}: this shard is of {}, the files in {} of {} shards", step, shard_->count,
                 folder_.string(), files.count);
  if (files.present.count(shard_->index)) {
    check(shard_->index, shard_->count);
    Stop(step, "was done before", 0);
  }
  const auto start = std::chrono::steady_clock::now();
  const std::vector<uint32_t> ids = ids_of(shard_->index, shard_->count);
  ExtractImageFeatures(tasks, std::vector<image_t>(ids.begin(), ids.end()));
  BinaryWriter body;
  body.WriteVector(ids);
  fs::create_directories(folder_);
  WriteBinaryFile(ShardPath(step, shard_->index, shard_->count), kShardMagic, kShardVersion,
                  EncodeShard(fingerprint_, {step, shard_->index, shard_->count, body.buffer()}));
  Stop(step, fmt::format("extracted the features of {} images", ids.size()), SecondsSince(start));
}

std::vector<std::vector<ScoredImage>> ShardedGraphExecutor::Retrieve(const GraphTasks& tasks, const Retriever& retriever,
                                                                     int top_k, int exclude_temporal_window) {
  const fs::path path = folder_ / "retrieval.g3s";
  const size_t n = tasks.images->NumImages();
  const std::string key = fmt::format("{} k={} window={}", fingerprint_, top_k, exclude_temporal_window);
  if (fs::exists(path)) {
    uint32_t version = 0;
    const std::string payload = ReadBinaryFile(path, kRetrievalMagic, kRetrievalVersion, &version);
    BinaryReader reader(payload, path.string());
    G3AR_CHECK_ARG(reader.ReadString("fingerprint") == key, "{} was written for other options or images: remove {} "
                   "to start the sharded graph again", path.string(), folder_.string());
    G3AR_CHECK_ARG(reader.Read<uint64_t>("images") == n, "{}: lists for another number of images", path.string());
    std::vector<std::vector<ScoredImage>> lists(n);
    for (auto& list : lists) {
      const std::vector<uint32_t> ids = reader.ReadVector<uint32_t>("ids");
      const std::vector<double> scores = reader.ReadVector<double>("scores");
      G3AR_CHECK_ARG(ids.size() == scores.size(), "{}: damaged list", path.string());
      for (size_t k = 0; k < ids.size(); ++k) {
        G3AR_CHECK_ARG(ids[k] < n, "{}: image id {} of {} images", path.string(), ids[k], n);
        list.push_back({ids[k], scores[k]});
      }
    }
    reader.ExpectEnd();
    return lists;
  }
  if (shard_) LogWarning("{} is missing: this shard computes the retrieval itself (a gather after the features "
                         "step computes it once for all)", path.string());
  std::vector<std::vector<ScoredImage>> lists = local_.Retrieve(tasks, retriever, top_k, exclude_temporal_window);
  BinaryWriter writer;
  writer.WriteString(key);
  writer.Write<uint64_t>(n);
  for (const auto& list : lists) {
    std::vector<uint32_t> ids;
    std::vector<double> scores;
    for (const ScoredImage& s : list) {
      ids.push_back(s.image_id);
      scores.push_back(s.score);
    }
    writer.WriteVector(ids);
    writer.WriteVector(scores);
  }
  fs::create_directories(folder_);
  WriteBinaryFile(path, kRetrievalMagic, kRetrievalVersion, writer.buffer());
  return lists;
}

std::vector<VerificationResult> ShardedGraphExecutor::Verify(const GraphTasks& tasks, size_t round,
                                                             const std::vector<CandidatePair>& pairs,
                                                             const std::string& label) {
  if (pairs.empty()) return {};
  const std::string step = fmt::format("round{}", round);
  // Slices of the pairs in key order (a shard's pairs share images), as LocalGraphExecutor verifies them.
  const std::vector<size_t> order = PairKeyOrder(pairs);
  const auto slice_of = [&](int index, int count) {
    const auto [begin, end] = Slice(pairs.size(), index, count);
    return std::vector<size_t>(order.begin() + static_cast<std::ptrdiff_t>(begin),
                               order.begin() + static_cast<std::ptrdiff_t>(end));
  };
  const auto pairs_of = [&](const std::vector<size_t>& slice) {
    std::vector<CandidatePair> out;
    for (size_t k : slice) out.push_back(pairs[k]);
    return out;
  };
  const auto load = [&](int index, int count) {
    const fs::path path = ShardPath(step, index, count);
    return DecodeVerifications(LoadShard(path, fingerprint_, step, index, count), pairs_of(slice_of(index, count)),
                               path.string() + " (its pairs are not this run's: were the options or images changed?)");
  };
  const StepFiles files = Scan(step);
  if (files.Complete()) {
    std::vector<VerificationResult> results(pairs.size());
    for (int index = 0; index < files.count; ++index) {
      std::vector<VerificationResult> part = load(index, files.count);
      const std::vector<size_t> slice = slice_of(index, files.count);
      for (size_t k = 0; k < slice.size(); ++k) results[slice[k]] = std::move(part[k]);
    }
    return results;
  }
  const std::string what = fmt::format("{} pairs of '{}'", pairs.size(), label);
  if (!shard_) Stop(step, what, 0);
  G3AR_CHECK_ARG(files.count == 0 || files.count == shard_->count,
                 "graph step {}: this shard is of {}, the files in {} of {} shards", step, shard_->count,
                 folder_.string(), files.count);
  if (files.present.count(shard_->index)) {
    load(shard_->index, shard_->count);
    Stop(step, fmt::format("was done before ({})", what), 0);
  }
  const auto start = std::chrono::steady_clock::now();
  const std::vector<CandidatePair> mine = pairs_of(slice_of(shard_->index, shard_->count));
  const std::vector<VerificationResult> results = local_.Verify(tasks, round, mine, label);
  fs::create_directories(folder_);
  WriteBinaryFile(ShardPath(step, shard_->index, shard_->count), kShardMagic, kShardVersion,
                  EncodeShard(fingerprint_, {step, shard_->index, shard_->count, EncodeVerifications(mine, results)}));
  Stop(step, fmt::format("verified {} of the {}", mine.size(), what), SecondsSince(start));
}

}  // namespace g3ar
