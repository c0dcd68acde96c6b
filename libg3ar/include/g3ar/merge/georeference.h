// Georeferenced output: each component of a Reconstruction moved by a Sim(3) into a local
// east-north-up frame in metres, fitted robustly (Huber IRLS) from its camera centres to the
// images' GPS positions (docs/conventions.md, "Frames"; consumer GPS is metres off, so the kernel
// scale is metres too).
#pragma once

#include <cstdint>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/image_collection.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/core/sim3.h"

namespace g3ar {

struct GeoreferenceOptions {
  double huber_m = 5.0;   // residuals above it weigh less (GPS outliers)
  size_t min_images = 3;  // GPS-tagged registered images a component needs
  // GPS positions whose standard deviation across their main direction is below this (a single
  // straight strip, within GPS noise) leave the rotation about that line open: not
  // georeferenced. A 30 m wide corridor has about 8.7 m.
  double min_cross_spread_m = 5.0;
  void Check() const;
};

struct GeoreferenceResult {
  uint32_t component = 0;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  // ENU origin: lat, lon (degrees), alt (m)
  Sim3d enu_from_world;                               // applied to the component
  size_t num_images = 0;                              // GPS-tagged images used
  double mean_error_m = 0, median_error_m = 0, max_error_m = 0;  // centre-to-GPS distances after
};

// Fits and applies the alignment to every component that qualifies (poses, camera centres and the
// component's points); components without enough GPS, or collinear, are left as they are and
// absent from the result.
// The GPS positions of the images that have one, in the local ENU frame Georeference fits to.
std::unordered_map<image_t, Eigen::Vector3d> GpsEnuPositions(const ImageCollection& images);

std::vector<GeoreferenceResult> Georeference(Reconstruction* reconstruction, const ImageCollection& images,
                                             const GeoreferenceOptions& options = {});

}  // namespace g3ar
