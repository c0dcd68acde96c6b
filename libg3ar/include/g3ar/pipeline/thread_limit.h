// `--threads N` for the whole process: g3ar's own pools (core/threading.h) and the libraries'
// that keep their own, so that N is what the process runs, not a floor.
#pragma once

namespace g3ar {

// num_threads > 0: at most that many threads busy at once. g3ar's pools take at most
// num_threads (SetThreadLimit); OpenCV's parallel loops run inside the calling thread
// (cv::setNumThreads(1)), since g3ar already runs OpenCV's work in its own pools; Ceres gets the
// same count through the stages' options; the TorchScript backbone sets torch's intra-op pool to
// it (and the Python backbones likewise). num_threads <= 0 leaves everything as it is.
void ApplyThreadLimit(int num_threads);

// No limit: g3ar's pools take all cores again, OpenCV its default pool.
void RemoveThreadLimit();

}  // namespace g3ar
