// Ground-truth co-visibility of synthetic views, for judging a proximity graph: the footprint
// overlap of view i with view j is the fraction of i's visible surface (sampled on a coarse
// depth raster) that projects into j and is not occluded there.
#pragma once

#include <vector>

#include <Eigen/Geometry>

#include "g3ar/synth/survey.h"

namespace g3ar {

class CoVisibility {
 public:
  // `cam_from_world` per view; depth rasters rendered at `downscale` (8: 1/8 of the camera's
  // size per side), sampled every `stride` pixels.
  CoVisibility(const Scene& scene, const Camera& camera, std::vector<Rigid3d> cam_from_world, int downscale = 8,
               int stride = 2);
  // The survey's views in the order of `names` (image names as written to the dataset).
  static CoVisibility ForImages(const SyntheticSurvey& survey, const std::vector<std::string>& names,
                                int downscale = 8, int stride = 2);

  size_t NumViews() const { return poses_.size(); }
  // Fraction of view i's sampled surface points seen by view j (depth agrees within 3%).
  double Overlap(size_t i, size_t j) const;

 private:
  Camera camera_;
  std::vector<Rigid3d> poses_;
  std::vector<RenderedView> depth_;
  std::vector<Eigen::AlignedBox3d> bounds_;  // per view: its surface points' world box, grown (see .cc)
  int stride_ = 2;
};

}  // namespace g3ar
