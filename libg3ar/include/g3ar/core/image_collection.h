// The input images of a survey: one id space for the whole collection, with the flight
// (sequence) each image belongs to, its order in that flight and the optional priors a manifest
// or EXIF provides (time, GPS, intrinsics, attitude).
//
// Two sources (docs/formats.md, "Dataset layout", "Manifest"):
//  - a manifest CSV with a header; only `file` (relative to the images folder) is required;
//    known columns: sequence, frame, datetime, lat, lon, alt, fx, fy, cx, cy, focal_mm,
//    focal_35mm, sensor_width_mm, roll_deg, pitch_deg, yaw_deg; others are ignored;
//  - a folder of images: each subfolder of images/ is one flight (images directly in images/ form
//    a flight of their own), frames in file-name order.
// Either way the photos' EXIF/XMP fill what the source leaves empty (read_metadata).
// Image ids are assigned in (sequence, frame, file) order, sequence ids in order of first
// appearance (manifest) or of folder name (folders).
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/types.h"

namespace g3ar {

struct GpsPosition {
  double latitude = 0;   // WGS84 degrees
  double longitude = 0;  // WGS84 degrees
  double altitude = 0;   // metres
};

struct IntrinsicsPrior {
  // Pixels of the stored image.
  std::optional<double> fx, fy, cx, cy;
  // Millimetres: the lens focal length, its 35 mm equivalent, the sensor width (EXIF).
  std::optional<double> focal_mm, focal_35mm, sensor_width_mm;
  bool HasPixelFocal() const { return fx.has_value(); }
};

struct ImageInfo {
  image_t image_id = kInvalidImageId;  // 0 .. n-1 by sequence, frame, then name
  std::string name;  // path relative to the images folder, '/' separated
  sequence_t sequence_id = kInvalidSequenceId;  // its flight (sequence_names() index)
  int frame = 0;  // order within the sequence
  // False when the source gave no frame order (manifest without `frame`): `frame` is then only
  // the row order, and stages must not treat neighbours in it as temporal neighbours.
  bool has_frame = true;
  std::optional<double> timestamp;  // seconds since 1970-01-01 UTC
  std::optional<GpsPosition> gps;  // from the manifest, else EXIF/XMP
  IntrinsicsPrior intrinsics;  // what is known of the camera before reconstruction
  std::optional<Eigen::Vector3d> attitude_deg;  // roll, pitch, yaw
};

// GPS a consumer or survey receiver cannot have given: the bounds of DropImplausibleGps.
constexpr double kMinGpsAltitude = -1000.0;             // metres (the Dead Sea shore is -430 m)
constexpr double kMaxGpsAltitude = 30000.0;             // metres (above any survey aircraft)
constexpr double kMaxGpsDistanceFromMedian = 200000.0;  // metres from the collection's median position
constexpr double kMaxGpsAltitudeFromMedian = 5000.0;    // metres from the collection's median altitude
constexpr double kMetresPerDegree = 111319.49;          // of latitude (and of longitude at the equator)

// Removes, with one warning naming the files, each GPS position that is not finite, lies outside
// [-90, 90] x [-180, 180] or [kMinGpsAltitude, kMaxGpsAltitude], or lies more than
// kMaxGpsDistanceFromMedian from the median position or kMaxGpsAltitudeFromMedian from the median
// altitude of the others (a receiver's glitch: 0, 0 or an altitude of 1e7 m would move the
// local ENU origin by hundreds of kilometres). Returns how many were removed. Datasets read
// from disk pass through it.
size_t DropImplausibleGps(std::vector<ImageInfo>* images);

struct ImageCollectionOptions {
  // Throw when a listed image file does not exist (the message lists the missing files).
  bool require_files = true;
  // Fill what the manifest leaves empty (time, GPS, focal length, sensor width, attitude) from
  // each photo's EXIF/XMP (core/image_metadata.h); a photo whose metadata cannot be read keeps
  // its manifest values only.
  bool read_metadata = true;
  // File extensions (lower case) picked up when scanning folders.
  std::vector<std::string> extensions = {".jpg", ".jpeg", ".png", ".tif", ".tiff"};
  void Check() const;
};

class ImageCollection {
 public:
  ImageCollection() = default;

  // Scans `images_root`: each subfolder (recursively) is a flight named by its relative path.
  static ImageCollection FromFolders(const std::filesystem::path& images_root,
                                     const ImageCollectionOptions& options = {});
  // Reads a manifest CSV; file paths are relative to `images_root`.
  static ImageCollection FromManifest(const std::filesystem::path& manifest_csv,
                                      const std::filesystem::path& images_root,
                                      const ImageCollectionOptions& options = {});
  // DATASET/images with DATASET/metadata.csv when present, else the folder layout.
  static ImageCollection FromDataset(const std::filesystem::path& dataset_root,
                                     const ImageCollectionOptions& options = {});
  // Builds a collection from already-filled records (ids and sequence ids are reassigned).
  static ImageCollection FromImages(std::vector<ImageInfo> images,
                                    std::vector<std::string> sequence_names,
                                    std::filesystem::path images_root = {});

  size_t NumImages() const { return images_.size(); }
  size_t NumSequences() const { return sequence_names_.size(); }
  const std::vector<ImageInfo>& images() const { return images_; }
  const ImageInfo& Image(image_t image_id) const;
  // An image as logs and reports name it: "12 (nadir/IMG_0482.JPG)"; the id alone when no image
  // of the collection has it.
  std::string Label(image_t image_id) const;
  const std::vector<std::string>& sequence_names() const { return sequence_names_; }
  // Image ids of one sequence in frame order.
  const std::vector<image_t>& SequenceImages(sequence_t sequence_id) const;
  std::optional<image_t> FindImage(const std::string& name) const;
  std::filesystem::path ImagePath(image_t image_id) const { return images_root_ / Image(image_id).name; }
  const std::filesystem::path& images_root() const { return images_root_; }

  // Writes the collection as a manifest CSV that FromManifest reads back unchanged.
  void WriteManifest(const std::filesystem::path& manifest_csv) const;
  // The manifest's text, as WriteManifest writes it.
  std::string ManifestText() const;

 private:
  // The collection of `images` (ids, priors and checks by Finalize).
  static ImageCollection Make(std::filesystem::path images_root, std::vector<ImageInfo> images,
                              std::vector<std::string> sequence_names, const ImageCollectionOptions* options);
  void Finalize(const ImageCollectionOptions* options);

  std::filesystem::path images_root_;
  std::vector<ImageInfo> images_;
  std::vector<std::string> sequence_names_;
  std::vector<std::vector<image_t>> sequence_images_;
  std::map<std::string, image_t> image_by_name_;
};

// Parses ISO 8601 date-times ("2024-05-01T10:20:30.5Z", "+02:00" offsets, a space instead of
// 'T') and EXIF's "2024:05:01 10:20:30"; returns seconds since 1970-01-01 UTC (no offset: UTC).
double ParseDateTime(const std::string& text);
// Formats seconds since 1970-01-01 UTC as "2024-05-01T10:20:30.500000Z" (microseconds).
std::string FormatDateTime(double seconds_since_epoch);

// The ENU origin for a collection: the mean GPS position (lat, lon, alt) of its GPS-tagged
// images. Throws std::invalid_argument when none has one.
Eigen::Vector3d EnuOriginOf(const ImageCollection& images);

}  // namespace g3ar
