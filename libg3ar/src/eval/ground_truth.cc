#include "g3ar/eval/ground_truth.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <unordered_map>
#include <vector>

#include "g3ar/core/error.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/io/ply.h"

namespace g3ar {
namespace fs = std::filesystem;

EvaluationResult EvaluateAgainstGroundTruth(const Reconstruction& reconstruction, const ImageCollection& images,
                                            const fs::path& gt_folder) {
  const ColmapModel model = ReadColmapTextModel(gt_folder);
  std::unordered_map<camera_t, const Camera*> cameras;
  for (const Camera& camera : model.cameras) cameras[camera.camera_id] = &camera;
  EvaluationResult result;
  std::vector<RegisteredImage> reference;
  for (const ColmapImage& image : model.images) {
    const std::optional<image_t> id = images.FindImage(image.name);
    if (!id) {
      ++result.reference_unmatched;
      continue;
    }
    RegisteredImage entry;
    entry.image_id = *id;
    entry.cam_from_world = image.cam_from_world;
    const auto camera = cameras.find(image.camera_id);
    if (camera != cameras.end()) entry.camera = *camera->second;
    reference.push_back(entry);
  }
  G3AR_CHECK_ARG(!reference.empty(), "{}: none of its {} images is in the collection ({} images)", gt_folder.string(),
                 model.images.size(), images.NumImages());
  result.poses = EvaluatePoses(reconstruction, reference);
  Eigen::Vector3d low = Eigen::Vector3d::Constant(INFINITY), high = -low;
  for (const RegisteredImage& image : reference) {
    low = low.cwiseMin(image.ProjectionCenter());
    high = high.cwiseMax(image.ProjectionCenter());
  }
  result.extent = (high - low).norm();
  result.ate_relative = result.extent > 0 ? result.poses.ate_rmse / result.extent : 0.0;

  const fs::path ply = gt_folder / "points.ply";
  if (fs::exists(ply) && reconstruction.NumPoints() > 0) {
    // Each component's points go to the reference frame with that component's pose alignment.
    // The distances are measured for at most kMaxQueries points of each cloud against the whole
    // other one; only an estimate beyond kMaxTree points is thinned (uniform stride) for its
    // search tree.
    constexpr size_t kMaxQueries = 300000, kMaxTree = 1000000;
    std::map<uint32_t, Sim3d> alignment(result.poses.component_alignments.begin(),
                                        result.poses.component_alignments.end());
    std::vector<Eigen::Vector3d> estimated;
    for (size_t k = 0; k < reconstruction.NumPoints(); ++k) {
      const auto it = alignment.find(reconstruction.point_component[k]);
      if (it == alignment.end()) continue;
      estimated.push_back(it->second * reconstruction.points.row(k).transpose().cast<double>());
    }
    const PointCloud truth = ReadPly(ply);
    if (!estimated.empty() && !truth.points.empty()) {
      const size_t stride = (estimated.size() + kMaxTree - 1) / kMaxTree;
      Points3d estimate_points((estimated.size() + stride - 1) / stride, 3);
      for (size_t k = 0, row = 0; k < estimated.size(); k += stride, ++row) {
        estimate_points.row(row) = estimated[k].transpose();
      }
      Points3d truth_points(truth.points.size(), 3);
      for (size_t k = 0; k < truth.points.size(); ++k) truth_points.row(k) = truth.points[k].cast<double>().transpose();
      result.chamfer = ComputeChamferL1(estimate_points, truth_points, -1, kMaxQueries);
    }
  }
  return result;
}

}  // namespace g3ar
