#include "g3ar/synth/covisibility.h"

#include <cmath>

#include "g3ar/core/error.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace {
// The camera-frame point at depth z behind pixel (u, v).
Eigen::Vector3d Backproject(const Camera& camera, int u, int v, float z) {
  return {z * (u - camera.cx) / camera.fx, z * (v - camera.cy) / camera.fy, z};
}
}  // namespace

CoVisibility::CoVisibility(const Scene& scene, const Camera& camera, std::vector<Rigid3d> cam_from_world,
                           int downscale, int stride)
    : poses_(std::move(cam_from_world)), stride_(stride) {
  G3AR_CHECK_ARG(downscale >= 1 && stride >= 1, "CoVisibility: downscale and stride must be >= 1");
  const int width = std::max(1, camera.width / downscale), height = std::max(1, camera.height / downscale);
  camera_ = camera.Rescaled(static_cast<double>(width) / camera.width, static_cast<double>(height) / camera.height,
                            width, height);
  RenderOptions depth_only;
  depth_only.render_color = false;
  depth_.resize(poses_.size());
  bounds_.resize(poses_.size());
  ParallelFor(poses_.size(), -1, [&](size_t i) {
    depth_[i] = RenderView(scene, camera_, poses_[i], depth_only);
    // The world box of every surface point the view sees, grown by what a match in Overlap may
    // differ from it by (3% of the depth, plus half a pixel of rounding): a view whose box misses
    // it sees none of another's points.
    Eigen::AlignedBox3d& box = bounds_[i];
    const Rigid3d world_from_i = poses_[i].Inverse();
    float far = 0;
    for (int v = 0; v < camera_.height; ++v) {
      for (int u = 0; u < camera_.width; ++u) {
        const float z = depth_[i].depth(v, u);
        if (z <= 0) continue;
        far = std::max(far, z);
        box.extend(world_from_i * Backproject(camera_, u, v, z));
      }
    }
    const double grow = far * (0.03 + 1.0 / std::min(camera_.fx, camera_.fy));
    if (!box.isEmpty()) box = Eigen::AlignedBox3d(box.min().array() - grow, box.max().array() + grow);
  });
}

CoVisibility CoVisibility::ForImages(const SyntheticSurvey& survey, const std::vector<std::string>& names,
                                     int downscale, int stride) {
  std::vector<Rigid3d> poses;
  poses.reserve(names.size());
  for (const std::string& name : names) {
    const std::optional<size_t> index = survey.FindImage(name);
    G3AR_CHECK_ARG(index.has_value(), "image '{}' is not part of the synthetic survey", name);
    poses.push_back(survey.images()[*index].cam_from_world);
  }
  return CoVisibility(survey.scene(), survey.camera(), std::move(poses), downscale, stride);
}

double CoVisibility::Overlap(size_t i, size_t j) const {
  G3AR_CHECK_ARG(i < poses_.size() && j < poses_.size(), "CoVisibility: view index out of range");
  if (!bounds_[i].intersects(bounds_[j])) return 0.0;  // j sees nothing where i's points are
  int seen = 0, total = 0;
  const Rigid3d world_from_i = poses_[i].Inverse();
  for (int v = 0; v < camera_.height; v += stride_) {
    for (int u = 0; u < camera_.width; u += stride_) {
      const float z = depth_[i].depth(v, u);
      if (z <= 0) continue;
      ++total;
      const Eigen::Vector3d in_j = poses_[j] * (world_from_i * Backproject(camera_, u, v, z));
      if (in_j.z() <= 0) continue;
      const Eigen::Vector2d p = camera_.ImgFromCam(in_j);
      const int pu = static_cast<int>(std::lround(p.x())), pv = static_cast<int>(std::lround(p.y()));
      if (pu < 0 || pv < 0 || pu >= camera_.width || pv >= camera_.height) continue;
      seen += std::abs(depth_[j].depth(pv, pu) - in_j.z()) < 0.03 * in_j.z();
    }
  }
  return total > 0 ? static_cast<double>(seen) / total : 0.0;
}

}  // namespace g3ar
