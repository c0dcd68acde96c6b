// A parallel loop over independent tasks on std::threads. An exception thrown by a task stops
// the remaining ones and is rethrown in the caller.
#pragma once

#include <cstddef>
#include <functional>

namespace g3ar {

// Number of threads to use for a request: <= 0 means all hardware threads; never more than the
// process's thread limit, when one is set.
int ResolveNumThreads(int requested);

// The process's thread limit (`--threads N`, PipelineOptions::num_threads > 0): every pool g3ar
// starts through ResolveNumThreads stays within it. Process-wide, as OpenCV's and torch's own
// settings are; <= 0 removes it. The pipeline also caps OpenCV's and torch's pools
// (pipeline/thread_limit.h).
void SetThreadLimit(int max_threads);
int ThreadLimit();  // 0: none

// Calls body(i) for i in [0, count) on up to num_threads threads (dynamic scheduling).
void ParallelFor(size_t count, int num_threads, const std::function<void(size_t)>& body);

// The process's peak resident memory so far (the high-water mark, bytes).
size_t PeakResidentBytes();

}  // namespace g3ar
