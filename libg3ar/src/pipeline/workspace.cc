#include "g3ar/pipeline/workspace.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <chrono>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <type_traits>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/binary_io.h"
#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

constexpr const char* kStageFolders[kNumStages] = {"images", "graph", "chunks", "predictions", "merge"};

// Warns once per path and process.
void WarnOnce(const fs::path& path, const std::string& message) {
  static std::mutex mutex;
  static std::set<std::string> warned;
  std::lock_guard<std::mutex> lock(mutex);
  if (warned.insert(path.string()).second) LogWarning("{}", message);
}

// A record (stage.json, a prediction's sidecar): nullopt when it is missing, and when it is
// empty or torn (a disk that filled under an older g3ar, a copy cut short), which is reported
// once: the stage or chunk is then computed again and the record written anew.
std::optional<nlohmann::json> ReadJsonFile(const fs::path& path) {
  if (!fs::exists(path)) return std::nullopt;
  std::ifstream in(path);
  try {
    nlohmann::json json = nlohmann::json::parse(in);
    if (json.is_object()) return json;
    WarnOnce(path, fmt::format("{} is damaged (not a JSON object); treating it as missing: what it records is "
                               "computed again", path.string()));
  } catch (const nlohmann::json::exception& error) {
    WarnOnce(path, fmt::format("{} is damaged ({}); treating it as missing: what it records is computed again",
                               path.string(), error.what()));
  }
  return std::nullopt;
}

// A record's field, `fallback` when it is absent. Of another JSON type, or a number outside the
// field's range, it is std::invalid_argument: found by fuzz_workspace_records, nlohmann's get<int>
// of 3.3e30 was a float-to-int overflow (undefined behaviour), and of a string a type_error.
template <typename T>
T WholeNumber(const nlohmann::json& value, const char* key) {
  static_assert(std::is_integral_v<T>);
  const bool fits = value.is_number_unsigned() ? value.get<uint64_t>() <= uint64_t{std::numeric_limits<T>::max()}
                    : value.is_number_integer()
                        ? value.get<int64_t>() >= int64_t{std::numeric_limits<T>::min()} &&
                              (std::is_unsigned_v<T> || value.get<int64_t>() <= int64_t(std::numeric_limits<T>::max()))
                        : false;
  G3AR_CHECK_ARG(fits, "field '{}' is not a whole number in [{}, {}]", key, std::numeric_limits<T>::min(),
                 std::numeric_limits<T>::max());
  return value.get<T>();
}

template <typename T>
std::vector<T> WholeNumbers(const nlohmann::json& value, const char* key) {
  G3AR_CHECK_ARG(value.is_array(), "field '{}' is not a list", key);
  std::vector<T> numbers;
  for (const nlohmann::json& number : value) numbers.push_back(WholeNumber<T>(number, key));
  return numbers;
}

template <typename T>
T Field(const nlohmann::json& json, const char* key, T fallback) {
  const auto it = json.find(key);
  if (it == json.end()) return fallback;
  if constexpr (std::is_same_v<T, std::string>) {
    G3AR_CHECK_ARG(it->is_string(), "field '{}' is not a string", key);
    return it->get<std::string>();
  } else if constexpr (std::is_floating_point_v<T>) {
    G3AR_CHECK_ARG(it->is_number() && std::isfinite(it->get<double>()), "field '{}' is not a finite number", key);
    return it->get<T>();
  } else {
    return WholeNumber<T>(*it, key);
  }
}

// Written next to the target and renamed over it: a crash never leaves half a file.
void WriteJsonFile(const fs::path& path, const nlohmann::json& json) { WriteTextFile(path, json.dump(2) + "\n"); }

}  // namespace

std::string HostName() {
  std::array<char, 256> name{};
  if (gethostname(name.data(), name.size() - 1) != 0) return "unknown";
  return name.data();
}

const char* StageName(Stage stage) {
  switch (stage) {
    case Stage::kImages:
      return "images";
    case Stage::kGraph:
      return "graph";
    case Stage::kChunks:
      return "chunk";
    case Stage::kInfer:
      return "infer";
    case Stage::kMerge:
      return "merge";
  }
  return "unknown";
}

Stage StageFromName(const std::string& name) {
  return EnumFromName(name, std::array{Stage::kImages, Stage::kGraph, Stage::kChunks, Stage::kInfer, Stage::kMerge},
                      &StageName, "stage");
}

Workspace::Workspace(fs::path root) : root_(std::move(root)) {
  G3AR_CHECK_ARG(!root_.empty(), "workspace: the folder is empty");
  G3AR_CHECK_ARG(!fs::exists(root_) || fs::is_directory(root_), "workspace {} exists and is not a folder",
                 root_.string());
  fs::create_directories(root_);
}

fs::path Workspace::StageFolder(Stage stage) const { return root_ / kStageFolders[static_cast<int>(stage)]; }

fs::path Workspace::PredictionPath(chunk_t chunk_id) const {
  return StageFolder(Stage::kInfer) / fmt::format("chunk_{:05d}.g3p", chunk_id);
}

std::optional<StageRecord> Workspace::ReadRecord(Stage stage) const {
  const fs::path path = StageFolder(stage) / "stage.json";
  const auto json = ReadJsonFile(path);
  if (!json) return std::nullopt;
  StageRecord record;
  try {
    record.fingerprint = Field<std::string>(*json, "fingerprint", "");
    record.seconds = Field(*json, "seconds", 0.0);
    record.peak_rss_bytes = Field(*json, "peak_rss_bytes", size_t{0});
    record.finished_at = Field<std::string>(*json, "finished_at", "");
  } catch (const std::invalid_argument& error) {  // a field of another type or range
    WarnOnce(path, fmt::format("{} is damaged ({}); treating it as missing: what it records is computed again",
                               path.string(), error.what()));
    return std::nullopt;
  }
  return record;
}

bool Workspace::HasResult(Stage stage, const std::string& fingerprint, const std::vector<fs::path>& files) const {
  const std::optional<StageRecord> record = ReadRecord(stage);
  if (!record || record->fingerprint != fingerprint) return false;
  return std::all_of(files.begin(), files.end(), [](const fs::path& file) { return fs::exists(file); });
}

void Workspace::RecordResult(Stage stage, const std::string& fingerprint, double seconds) const {
  WriteRecord(stage, {fingerprint, seconds, PeakResidentBytes(), NowUtc()});
}

void Workspace::WriteRecord(Stage stage, const StageRecord& record) const {
  WriteJsonFile(StageFolder(stage) / "stage.json", {{"stage", StageName(stage)},
                                                    {"fingerprint", record.fingerprint},
                                                    {"seconds", record.seconds},
                                                    {"peak_rss_bytes", record.peak_rss_bytes},
                                                    {"finished_at", record.finished_at}});
}

void Workspace::ForgetRecord(Stage stage) const {
  fs::remove(StageFolder(stage) / "stage.json");
  if (stage != Stage::kInfer || !fs::exists(StageFolder(stage))) return;
  for (const fs::directory_entry& entry : fs::directory_iterator(StageFolder(stage))) {
    if (entry.path().extension() == ".json") fs::remove(entry.path());  // sidecars and rescue.json
  }
}

fs::path Workspace::PredictionRecordPath(chunk_t chunk_id) const {
  return PredictionPath(chunk_id).replace_extension(".json");
}

void Workspace::ForgetPrediction(chunk_t chunk_id) const { fs::remove(PredictionRecordPath(chunk_id)); }

std::optional<PredictionRecord> Workspace::ReadPredictionRecord(chunk_t chunk_id) const {
  const fs::path path = PredictionRecordPath(chunk_id);
  const auto json = ReadJsonFile(path);
  if (!json) return std::nullopt;
  PredictionRecord record;
  try {
    record.fingerprint = Field<std::string>(*json, "fingerprint", "");
    record.seconds = Field(*json, "seconds", 0.0);
    record.attempts = Field(*json, "attempts", 0);
    record.device = Field(*json, "device", size_t{0});
    record.backbone = Field<std::string>(*json, "backbone", "");
    record.host = Field<std::string>(*json, "host", "");
    if (const auto registered = json->find("registered"); registered != json->end()) {
      record.registered = WholeNumbers<image_t>(*registered, "registered");
    }
  } catch (const std::invalid_argument& error) {  // a field of another type or range
    WarnOnce(path, fmt::format("{} is damaged ({}); treating it as missing: the chunk is predicted again",
                               path.string(), error.what()));
    return std::nullopt;
  }
  return record;
}

void Workspace::WritePredictionRecord(chunk_t chunk_id, const PredictionRecord& record) const {
  WriteJsonFile(PredictionRecordPath(chunk_id), {{"chunk", chunk_id},
                                                  {"fingerprint", record.fingerprint},
                                                  {"seconds", record.seconds},
                                                  {"attempts", record.attempts},
                                                  {"device", record.device},
                                                  {"backbone", record.backbone},
                                                  {"host", record.host.empty() ? HostName() : record.host},
                                                  {"registered", record.registered}});
}

std::vector<chunk_t> Workspace::PredictedChunks(const std::string& fingerprint) const {
  std::vector<chunk_t> chunks;
  const fs::path folder = StageFolder(Stage::kInfer);
  if (!fs::exists(folder)) return chunks;
  for (const fs::directory_entry& entry : fs::directory_iterator(folder)) {
    const std::string name = entry.path().filename().string();
    unsigned id = 0;
    if (entry.path().extension() != ".g3p" || std::sscanf(name.c_str(), "chunk_%u.g3p", &id) != 1) continue;
    const auto record = ReadPredictionRecord(static_cast<chunk_t>(id));
    if (record && record->fingerprint == fingerprint) chunks.push_back(static_cast<chunk_t>(id));
  }
  std::sort(chunks.begin(), chunks.end());
  return chunks;
}

std::optional<std::vector<Chunk>> Workspace::ReadRescuePlan(const std::string& fingerprint) const {
  const fs::path path = RescuePlanPath();
  if (!fs::exists(path)) return std::nullopt;
  try {
    std::ifstream in(path);
    const nlohmann::json json = nlohmann::json::parse(in);
    if (json.at("fingerprint").get<std::string>() != fingerprint) return std::nullopt;
    std::vector<Chunk> chunks;
    for (const nlohmann::json& entry : json.at("chunks")) {
      Chunk chunk;
      chunk.chunk_id = WholeNumber<chunk_t>(entry.at("chunk"), "chunk");
      chunk.core_images = WholeNumbers<image_t>(entry.at("core_images"), "core_images");
      chunk.members = WholeNumbers<image_t>(entry.at("members"), "members");
      chunk.Check();
      chunks.push_back(std::move(chunk));
    }
    return chunks;
  } catch (const std::exception& error) {
    LogWarning("{} is not a rescue plan g3ar reads ({}); planning it again", path.string(), error.what());
    return std::nullopt;
  }
}

void Workspace::WriteRescuePlan(const std::string& fingerprint, const std::vector<Chunk>& chunks) const {
  nlohmann::json list = nlohmann::json::array();
  for (const Chunk& chunk : chunks) {
    list.push_back({{"chunk", chunk.chunk_id}, {"core_images", chunk.core_images}, {"members", chunk.members}});
  }
  fs::create_directories(RescuePlanPath().parent_path());
  WriteJsonFile(RescuePlanPath(), {{"fingerprint", fingerprint}, {"chunks", list}});
}

namespace {

std::mutex lock_mutex;
std::map<std::string, std::weak_ptr<WorkspaceLock>> process_locks;

// Removes the atomic writers' temporary files under `root` whose process is gone.
size_t RemoveStaleTemporaries(const fs::path& root) {
  size_t removed = 0;
  std::error_code error;
  for (fs::recursive_directory_iterator it(root, error), end; !error && it != end; it.increment(error)) {
    if (!IsAtomicTemporary(it->path())) continue;
    const long pid = AtomicTemporaryPid(it->path());
    if (pid > 0 && pid != ::getpid() && ::kill(static_cast<pid_t>(pid), 0) == 0) continue;  // still writing
    std::error_code ignored;
    removed += fs::remove(it->path(), ignored);
  }
  return removed;
}

}  // namespace

std::shared_ptr<WorkspaceLock> WorkspaceLock::Acquire(const fs::path& root) {
  // The process's locks are keyed by the folder's canonical path, taken once the folder exists:
  // of a folder not made yet weakly_canonical keeps a relative path as it is, so `ws` (the
  // command line's, before the run made it) and /abs/ws (the pipeline's) were two keys, and the
  // process's second flock refused it its own workspace.
  std::error_code error;
  if (!fs::exists(root, error)) fs::create_directories(root);
  fs::path canonical = fs::canonical(root, error);
  if (error) canonical = fs::absolute(root).lexically_normal();
  const std::string key = canonical.string();
  std::lock_guard<std::mutex> guard(lock_mutex);
  if (const auto held = process_locks[key].lock()) return held;
  const fs::path path = PathFor(root);
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    if (errno == EROFS || errno == EACCES) return nullptr;  // this process cannot write the workspace at all
    G3AR_THROW_RUNTIME("cannot open the workspace lock {}: {}", path.string(), std::strerror(errno));
  }
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int flock_error = errno;
    std::string holder(512, '\0');
    const ssize_t n = ::pread(fd, holder.data(), holder.size() - 1, 0);
    holder.resize(n > 0 ? static_cast<size_t>(n) : 0);
    while (!holder.empty() && (holder.back() == '\n' || holder.back() == '\0')) holder.pop_back();
    ::close(fd);
    if (flock_error != EWOULDBLOCK) {
      G3AR_THROW_RUNTIME("cannot lock the workspace {}: {}", root.string(), std::strerror(flock_error));
    }
    G3AR_THROW_RUNTIME("workspace {} is in use by another g3ar process ({}): wait for it to finish or stop it; one "
                       "process at a time writes a workspace (`g3ar info` reads it without waiting)",
                       root.string(), holder.empty() ? "holder unknown" : holder);
  }
  const std::string holder = fmt::format("pid {} on {}, since {}", ::getpid(), HostName(), NowUtc());
  // Where the note cannot be written the lock holds without it (a second process names no pid).
  if (::ftruncate(fd, 0) == 0) internal::WriteAll(fd, holder.data(), holder.size());
  std::shared_ptr<WorkspaceLock> lock(new WorkspaceLock(key, fd));
  lock->removed_temporaries_ = RemoveStaleTemporaries(root);
  if (lock->removed_temporaries_ > 0) {
    LogInfo("workspace {}: removed {} temporary files that interrupted runs left", root.string(),
            lock->removed_temporaries_);
  }
  process_locks[key] = lock;
  return lock;
}

WorkspaceLock::~WorkspaceLock() {
  std::lock_guard<std::mutex> guard(lock_mutex);
  const auto it = process_locks.find(key_);
  if (it != process_locks.end() && it->second.expired()) process_locks.erase(it);
  if (fd_ >= 0) ::close(fd_);  // releases the flock
}

std::string Fingerprint(const std::vector<std::string>& parts) {
  uint64_t hash = 14695981039346656037ull;
  const auto mix = [&](unsigned char byte) {
    hash ^= byte;
    hash *= 1099511628211ull;
  };
  for (const std::string& part : parts) {
    for (unsigned char byte : part) mix(byte);
    mix(0xff);  // separator: ("ab", "c") and ("a", "bc") differ
  }
  return fmt::format("{:016x}", hash);
}

std::string NowUtc() {
  const double seconds =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  return FormatDateTime(std::floor(seconds));
}

}  // namespace g3ar
