// What a photo's own metadata says about it: EXIF (time, GPS, focal length, sensor size through
// the focal-plane resolution) and XMP (DJI gimbal and senseFly attitude) of a JPEG, TIFF or PNG, read
// by libg3ar itself (no exiv2: its GPL would bind every program linking libg3ar); and the
// initial camera that a prior gives (docs/formats.md, "Dataset layout": a manifest's
// values win, the photo's metadata fills what the manifest leaves empty).
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include <Eigen/Core>

#include "g3ar/core/camera.h"
#include "g3ar/core/image_collection.h"

namespace g3ar {

struct ImageMetadata {
  int width = 0, height = 0;  // pixels of the stored image (0: not known)
  std::string make, model;
  std::optional<double> timestamp;  // DateTimeOriginal, seconds since 1970 (UTC assumed)
  std::optional<GpsPosition> gps;
  std::optional<double> focal_mm, focal_35mm;
  // From FocalPlaneXResolution and the stored width (PixelXDimension when present).
  std::optional<double> sensor_width_mm;
  std::optional<Eigen::Vector3d> attitude_deg;  // roll, pitch, yaw (DJI gimbal, senseFly IMU)
};

// Reads EXIF/XMP. Throws std::runtime_error when the file cannot be opened or parsed as an image;
// missing tags are left unset.
ImageMetadata ReadImageMetadata(const std::filesystem::path& path);

// Fills the fields of `image` that are unset from `metadata` (manifest values are kept).
void FillFromMetadata(const ImageMetadata& metadata, ImageInfo* image);

// Where an initial focal length came from.
enum class FocalSource { kPixels, kSensorWidth, kEquivalent35mm, kDefault };
const char* FocalSourceName(FocalSource source);

// The focal length used when no prior gives one: COLMAP's default, 1.2 x the longer side
// (a horizontal field of view of about 45 degrees on a 4:3 image); bundle adjustment refines it.
constexpr double kDefaultFocalFactor = 1.2;

// The initial pinhole camera of a width x height image from its prior, in this order: pixel
// intrinsics (fx, fy, cx, cy), focal_mm / sensor_width_mm x width, focal_35mm / 36 x the longer
// side, default_focal_factor x the longer side. Principal point at the centre unless given.
Camera CameraFromPrior(const IntrinsicsPrior& prior, int width, int height,
                       double default_focal_factor = kDefaultFocalFactor, FocalSource* source = nullptr);

}  // namespace g3ar
