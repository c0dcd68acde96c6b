// Progress of a long stage: a bar redrawn on stderr when stderr is a terminal, nothing when it
// is not (CI logs, notebooks); an optional callback receives every update either way, and the
// process's progress sink (SetProgressSink: a notebook's tqdm bars, g3ar.progress) a throttled
// stream of them. Thread-safe: workers call Advance() concurrently.
#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>

namespace g3ar {

enum class ProgressDisplay {
  kAuto,    // a bar when stderr is a terminal and the log level is info or lower
  kAlways,  // always draw (tests of the renderer)
  kNever,
};

// What every reporter of the process tells, whatever its display: the label ("features",
// "infer", ...), how far it is, and finished once, last. Calls come from the reporter's threads,
// one at a time per reporter, at most every 100 ms per reporter (and always the first and the
// last). A sink that throws is warned about once and told nothing more by that reporter. An
// empty function removes the sink.
struct ProgressUpdate {
  uint64_t reporter = 0;  // which reporter (serial number within the process)
  std::string label;
  size_t done = 0;
  size_t total = 0;
  double seconds = 0;
  bool finished = false;
};
using ProgressSink = std::function<void(const ProgressUpdate&)>;
void SetProgressSink(ProgressSink sink);

class ProgressReporter {
 public:
  using Callback = std::function<void(size_t done, size_t total)>;

  ProgressReporter(std::string label, size_t total, ProgressDisplay display = ProgressDisplay::kAuto,
                   Callback callback = {});
  ~ProgressReporter();
  ProgressReporter(const ProgressReporter&) = delete;
  ProgressReporter& operator=(const ProgressReporter&) = delete;

  void Advance(size_t steps = 1);
  // Draws the final state and a newline (idempotent; also done by the destructor).
  void Finish();

  size_t done() const { return done_.load(); }
  size_t total() const { return total_; }
  bool drawing() const { return draw_; }
  double ElapsedSeconds() const;

  // The line the bar shows (exposed for tests): "label [#####.....] 50/100 2.0s".
  std::string Render() const;

  // Whether a default-display reporter would draw now.
  static bool TerminalAttached();

 private:
  void MaybeDraw(bool force);
  void Tell(bool finished);  // the progress sink, throttled

  std::string label_;
  size_t total_;
  bool draw_;
  Callback callback_;
  std::atomic<size_t> done_{0};
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
  std::mutex mutex_;
  bool finished_ = false;
  std::shared_ptr<const ProgressSink> sink_;  // the sink when the reporter started
  uint64_t serial_ = 0;
  std::chrono::steady_clock::time_point last_told_;
  std::mutex sink_mutex_;
  bool told_finished_ = false;
};

}  // namespace g3ar
