// A reconstruction against ground truth on disk: a COLMAP text model (what `g3ar synth` writes
// to DATASET/gt, or a reference reconstruction of real photos), optionally with points.ply.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>

#include "g3ar/core/image_collection.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/eval/metrics.h"

namespace g3ar {

// Evaluation against a ground-truth folder (a COLMAP text model, optionally points.ply).
struct EvaluationResult {
  PoseEvaluation poses;
  std::optional<ChamferDistance> chamfer;  // when the ground truth has points.ply
  double extent = 0;        // diagonal of the bounding box of the reference camera centres
  double ate_relative = 0;  // ate_rmse / extent
  size_t reference_unmatched = 0;  // ground-truth images not in the collection
};
// Reads `gt_folder` (cameras.txt, images.txt, optional points.ply) and compares `reconstruction`
// with it; images are matched by name. Writes nothing.
EvaluationResult EvaluateAgainstGroundTruth(const Reconstruction& reconstruction, const ImageCollection& images,
                                            const std::filesystem::path& gt_folder);

}  // namespace g3ar
