#include "g3ar/core/progress.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>

#include <fmt/format.h>

#include "g3ar/core/logging.h"

namespace g3ar {
namespace {

constexpr auto kRedrawInterval = std::chrono::milliseconds(100);
constexpr int kBarWidth = 30;

std::mutex sink_mutex;
std::shared_ptr<const ProgressSink> process_sink;
std::atomic<uint64_t> next_serial{1};

std::shared_ptr<const ProgressSink> CurrentSink() {
  std::lock_guard<std::mutex> lock(sink_mutex);
  return process_sink;
}

}  // namespace

void SetProgressSink(ProgressSink sink) {
  std::lock_guard<std::mutex> lock(sink_mutex);
  process_sink = sink ? std::make_shared<const ProgressSink>(std::move(sink)) : nullptr;
}

bool ProgressReporter::TerminalAttached() { return isatty(fileno(stderr)) != 0; }

ProgressReporter::ProgressReporter(std::string label, size_t total, ProgressDisplay display,
                                   Callback callback)
    : label_(std::move(label)),
      total_(total),
      draw_(display == ProgressDisplay::kAlways ||
            (display == ProgressDisplay::kAuto && TerminalAttached() &&
             LogEnabled(LogLevel::kInfo))),
      callback_(std::move(callback)),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_ - kRedrawInterval),
      sink_(CurrentSink()),
      serial_(next_serial++),
      last_told_(start_ - kRedrawInterval) {
  Tell(false);
}

ProgressReporter::~ProgressReporter() { Finish(); }

double ProgressReporter::ElapsedSeconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void ProgressReporter::Advance(size_t steps) {
  const size_t done = done_.fetch_add(steps) + steps;
  if (callback_) callback_(std::min(done, total_), total_);
  if (draw_) MaybeDraw(false);
  if (sink_) Tell(false);
}

void ProgressReporter::Tell(bool finished) {
  if (!sink_) return;
  std::unique_lock<std::mutex> lock(sink_mutex_, std::defer_lock);
  if (finished) {
    lock.lock();  // the last update always goes out
  } else if (!lock.try_lock()) {
    return;  // another thread is telling: this update is covered by the next one
  }
  if (told_finished_) return;
  const auto now = std::chrono::steady_clock::now();
  if (!finished && now - last_told_ < kRedrawInterval) return;
  last_told_ = now;
  told_finished_ = finished;
  const ProgressUpdate update{serial_, label_, std::min(done_.load(), total_), total_, ElapsedSeconds(), finished};
  try {
    (*sink_)(update);
  } catch (const std::exception& error) {  // a display's failure never stops the work
    LogWarning("progress display failed on '{}' (no more updates of it): {}", label_, error.what());
    told_finished_ = true;
  }
}

std::string ProgressReporter::Render() const {
  const size_t done = std::min(done_.load(), total_);
  const double fraction = total_ == 0 ? 1.0 : static_cast<double>(done) / total_;
  const int filled = static_cast<int>(fraction * kBarWidth + 0.5);
  return fmt::format("{} [{}{}] {}/{} {:.1f}s", label_, std::string(filled, '#'),
                     std::string(kBarWidth - filled, '.'), done, total_, ElapsedSeconds());
}

void ProgressReporter::MaybeDraw(bool force) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  const auto now = std::chrono::steady_clock::now();
  if (!force && now - last_draw_ < kRedrawInterval) return;
  last_draw_ = now;
  std::fprintf(stderr, "\r%s", Render().c_str());
  std::fflush(stderr);
}

void ProgressReporter::Finish() {
  if (draw_) {
    MaybeDraw(true);
    std::lock_guard<std::mutex> lock(mutex_);
    if (!finished_) {
      std::fputc('\n', stderr);
      std::fflush(stderr);
    }
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    finished_ = true;
  }
  Tell(true);
}

}  // namespace g3ar
