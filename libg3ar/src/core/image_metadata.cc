#include "g3ar/core/image_metadata.h"

#include <cmath>
#include <utility>

#include "exif_reader.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

using internal::TiffDirectories;
using internal::TiffIfd;
using internal::XmpProperties;

// EXIF 2.32 tag numbers: IFD0 (exiv2's Exif.Image), the Exif IFD (Exif.Photo), the GPS IFD.
constexpr uint16_t kMake = 0x010F, kModel = 0x0110, kDateTime = 0x0132;
constexpr uint16_t kDateTimeOriginal = 0x9003, kFocalLength = 0x920A, kPixelXDimension = 0xA002,
                   kFocalPlaneXResolution = 0xA20E, kFocalPlaneResolutionUnit = 0xA210,
                   kFocalLengthIn35mmFilm = 0xA405;
constexpr uint16_t kGpsLatitudeRef = 1, kGpsLatitude = 2, kGpsLongitudeRef = 3, kGpsLongitude = 4,
                   kGpsAltitudeRef = 5, kGpsAltitude = 6;

constexpr const char* kDjiNamespace = "http://www.dji.com/drone-dji/1.0/";
constexpr const char* kSenseFlyNamespace = "http://ns.sensefly.com/sensefly/1.0/";

std::optional<std::string> ExifText(const TiffDirectories& exif, TiffIfd ifd, uint16_t tag) {
  std::optional<std::string> text = exif.Text(ifd, tag);
  if (!text) return std::nullopt;
  while (!text->empty() && (text->back() == ' ' || text->back() == '\0')) text->pop_back();
  if (text->empty()) return std::nullopt;
  return text;
}

std::optional<double> XmpNumber(const XmpProperties& xmp, const char* namespace_uri, const char* prefix,
                                const char* name) {
  const auto text = xmp.Find(namespace_uri, prefix, name);
  if (!text) return std::nullopt;
  try {
    const double value = std::stod(*text);
    return std::isfinite(value) ? std::optional<double>(value) : std::nullopt;
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

// Degrees, minutes, seconds (three rationals) signed by the reference letter.
std::optional<double> GpsAngle(const TiffDirectories& exif, uint16_t tag, uint16_t ref_tag, char negative) {
  const auto d = exif.Number(TiffIfd::kGps, tag, 0), m = exif.Number(TiffIfd::kGps, tag, 1),
             s = exif.Number(TiffIfd::kGps, tag, 2);
  if (!d) return std::nullopt;
  double value = *d + m.value_or(0) / 60.0 + s.value_or(0) / 3600.0;
  const auto ref = ExifText(exif, TiffIfd::kGps, ref_tag);
  if (ref && !ref->empty() && (*ref)[0] == negative) value = -value;
  return value;
}

// Millimetres per unit of FocalPlaneResolutionUnit (2: inch, 3: cm, 4: mm, 5: um). The range
// check comes first: a rational unit may be any double, and converting one past INT_MAX to int
// is undefined.
std::optional<double> MillimetresPerUnit(double unit) {
  if (!(unit >= 0 && unit < 6)) return std::nullopt;
  switch (static_cast<int>(unit)) {
    case 2: return 25.4;
    case 3: return 10.0;
    case 4: return 1.0;
    case 5: return 1e-3;
    default: return std::nullopt;
  }
}

void ReadExif(const TiffDirectories& exif, ImageMetadata* metadata) {
  metadata->make = ExifText(exif, TiffIfd::kImage, kMake).value_or("");
  metadata->model = ExifText(exif, TiffIfd::kImage, kModel).value_or("");
  for (const auto& [ifd, tag] : {std::pair(TiffIfd::kExif, kDateTimeOriginal), std::pair(TiffIfd::kImage, kDateTime)}) {
    if (metadata->timestamp) break;
    if (const auto text = ExifText(exif, ifd, tag)) {
      try {
        metadata->timestamp = ParseDateTime(*text);
      } catch (const std::invalid_argument&) {
        // Cameras write "0000:00:00 00:00:00" when the clock was never set: no time then.
      }
    }
  }
  const auto lat = GpsAngle(exif, kGpsLatitude, kGpsLatitudeRef, 'S');
  const auto lon = GpsAngle(exif, kGpsLongitude, kGpsLongitudeRef, 'W');
  if (lat && lon && std::abs(*lat) <= 90 && std::abs(*lon) <= 180 && (*lat != 0 || *lon != 0)) {
    double altitude = exif.Number(TiffIfd::kGps, kGpsAltitude).value_or(0);
    const auto below = exif.Number(TiffIfd::kGps, kGpsAltitudeRef);
    if (below && *below == 1) altitude = -altitude;
    metadata->gps = GpsPosition{*lat, *lon, altitude};
  }
  if (const auto f = exif.Number(TiffIfd::kExif, kFocalLength); f && *f > 0) metadata->focal_mm = f;
  if (const auto f = exif.Number(TiffIfd::kExif, kFocalLengthIn35mmFilm); f && *f > 0) metadata->focal_35mm = f;
  const auto resolution = exif.Number(TiffIfd::kExif, kFocalPlaneXResolution);
  const auto unit = MillimetresPerUnit(exif.Number(TiffIfd::kExif, kFocalPlaneResolutionUnit).value_or(2));
  const double width = exif.Number(TiffIfd::kExif, kPixelXDimension).value_or(metadata->width);
  if (resolution && *resolution > 0 && unit && width > 0) {
    const double sensor_width = width / *resolution * *unit;
    if (sensor_width > 0.5 && sensor_width < 100) metadata->sensor_width_mm = sensor_width;
  }
}

void ReadXmp(const XmpProperties& xmp, ImageMetadata* metadata) {
  if (xmp.empty()) return;
  struct AttitudeKeys {
    const char *namespace_uri, *prefix, *roll, *pitch, *yaw;
  };
  // DJI gimbal (the camera's own attitude), then senseFly's aircraft IMU (camera body-fixed).
  for (const AttitudeKeys& keys :
       {AttitudeKeys{kDjiNamespace, "drone-dji", "GimbalRollDegree", "GimbalPitchDegree", "GimbalYawDegree"},
        AttitudeKeys{kSenseFlyNamespace, "sensefly", "RollAngle", "PitchAngle", "Heading"}}) {
    const auto roll = XmpNumber(xmp, keys.namespace_uri, keys.prefix, keys.roll),
               pitch = XmpNumber(xmp, keys.namespace_uri, keys.prefix, keys.pitch),
               yaw = XmpNumber(xmp, keys.namespace_uri, keys.prefix, keys.yaw);
    if (roll || pitch || yaw) {
      metadata->attitude_deg = Eigen::Vector3d(roll.value_or(0), pitch.value_or(0), yaw.value_or(0));
      return;
    }
  }
}

}  // namespace

ImageMetadata ReadImageMetadata(const std::filesystem::path& path) {
  const internal::ImageMetadataBlocks blocks = internal::ReadImageMetadataBlocks(path);
  ImageMetadata metadata;
  metadata.width = blocks.width;
  metadata.height = blocks.height;
  ReadExif(blocks.exif, &metadata);
  ReadXmp(XmpProperties(blocks.xmp), &metadata);
  return metadata;
}

void FillFromMetadata(const ImageMetadata& metadata, ImageInfo* image) {
  if (!image->timestamp) image->timestamp = metadata.timestamp;
  if (!image->gps) image->gps = metadata.gps;
  if (!image->attitude_deg) image->attitude_deg = metadata.attitude_deg;
  IntrinsicsPrior& prior = image->intrinsics;
  if (!prior.focal_mm) prior.focal_mm = metadata.focal_mm;
  if (!prior.focal_35mm) prior.focal_35mm = metadata.focal_35mm;
  if (!prior.sensor_width_mm) prior.sensor_width_mm = metadata.sensor_width_mm;
}

const char* FocalSourceName(FocalSource source) {
  switch (source) {
    case FocalSource::kPixels: return "pixels";
    case FocalSource::kSensorWidth: return "sensor-width";
    case FocalSource::kEquivalent35mm: return "35mm-equivalent";
    case FocalSource::kDefault: return "default";
  }
  return "unknown";
}

Camera CameraFromPrior(const IntrinsicsPrior& prior, int width, int height, double default_focal_factor,
                       FocalSource* source) {
  G3AR_CHECK_ARG(width > 0 && height > 0, "image size must be positive, got {}x{}", width, height);
  G3AR_CHECK_ARG(default_focal_factor > 0, "default focal factor must be positive, got {}", default_focal_factor);
  Camera camera = Camera::FromFieldOfView(width, height, 90.0);  // centre principal point
  const int longer = std::max(width, height);
  FocalSource used = FocalSource::kDefault;
  double focal = default_focal_factor * longer;
  if (prior.fx && *prior.fx > 0) {
    used = FocalSource::kPixels;
    focal = *prior.fx;
  } else if (prior.focal_mm && prior.sensor_width_mm && *prior.focal_mm > 0 && *prior.sensor_width_mm > 0) {
    used = FocalSource::kSensorWidth;
    focal = *prior.focal_mm / *prior.sensor_width_mm * width;
  } else if (prior.focal_35mm && *prior.focal_35mm > 0) {
    used = FocalSource::kEquivalent35mm;
    focal = *prior.focal_35mm / 36.0 * longer;
  }
  camera.fx = focal;
  camera.fy = used == FocalSource::kPixels && prior.fy ? *prior.fy : focal;
  if (used == FocalSource::kPixels) {
    // The prior is in COLMAP's convention (pixel centres at half pixels), the camera's first
    // pixel centre is (0, 0).
    if (prior.cx) camera.cx = *prior.cx - 0.5;
    if (prior.cy) camera.cy = *prior.cy - 0.5;
  }
  if (source != nullptr) *source = used;
  camera.Check();
  return camera;
}

}  // namespace g3ar
