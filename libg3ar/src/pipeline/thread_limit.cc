#include "g3ar/pipeline/thread_limit.h"

#include <opencv2/core/utility.hpp>

#include "g3ar/core/threading.h"

namespace g3ar {

void ApplyThreadLimit(int num_threads) {
  if (num_threads <= 0) return;
  SetThreadLimit(num_threads);
  // OpenCV's own loops (SIFT's pyramid, its resize) would add their pool to each of g3ar's
  // threads: 1 runs them in the thread that calls them.
  cv::setNumThreads(1);
}

void RemoveThreadLimit() {
  SetThreadLimit(0);
  cv::setNumThreads(-1);  // OpenCV's default
}

}  // namespace g3ar
