#include "g3ar/core/image_metadata.h"

#include <cmath>
#include <mutex>

#include <exiv2/exiv2.hpp>

#include "g3ar/core/error.h"

namespace g3ar {
namespace {

void InitializeExiv2() {
  static std::once_flag once;
  std::call_once(once, [] {
    Exiv2::XmpParser::initialize();
    Exiv2::LogMsg::setLevel(Exiv2::LogMsg::mute);  // warnings about odd maker notes are noise here
  });
}

std::optional<double> ExifNumber(const Exiv2::ExifData& exif, const char* key, long component = 0) {
  const auto it = exif.findKey(Exiv2::ExifKey(key));
  if (it == exif.end() || it->count() <= component) return std::nullopt;
  const Exiv2::Rational r = it->toRational(component);
  if (r.second == 0) return std::nullopt;
  const double value = static_cast<double>(r.first) / r.second;
  return std::isfinite(value) ? std::optional<double>(value) : std::nullopt;
}

std::optional<std::string> ExifText(const Exiv2::ExifData& exif, const char* key) {
  const auto it = exif.findKey(Exiv2::ExifKey(key));
  if (it == exif.end()) return std::nullopt;
  std::string text = it->toString();
  while (!text.empty() && (text.back() == ' ' || text.back() == '\0')) text.pop_back();
  if (text.empty()) return std::nullopt;
  return text;
}

// Looked up by key text: constructing an Exiv2::XmpKey throws for prefixes exiv2 does not know
// (drone-dji, sensefly).
std::optional<double> XmpNumber(const Exiv2::XmpData& xmp, const std::string& key) {
  for (const Exiv2::Xmpdatum& datum : xmp) {
    if (datum.key() != key) continue;
    try {
      const double value = std::stod(datum.toString());
      return std::isfinite(value) ? std::optional<double>(value) : std::nullopt;
    } catch (const std::exception&) {
      return std::nullopt;
    }
  }
  return std::nullopt;
}

// Degrees, minutes, seconds (three rationals) signed by the reference letter.
std::optional<double> GpsAngle(const Exiv2::ExifData& exif, const char* key, const char* ref_key, char negative) {
  const auto d = ExifNumber(exif, key, 0), m = ExifNumber(exif, key, 1), s = ExifNumber(exif, key, 2);
  if (!d) return std::nullopt;
  double value = *d + m.value_or(0) / 60.0 + s.value_or(0) / 3600.0;
  const auto ref = ExifText(exif, ref_key);
  if (ref && !ref->empty() && (*ref)[0] == negative) value = -value;
  return value;
}

// Millimetres per unit of FocalPlaneResolutionUnit (2: inch, 3: cm, 4: mm, 5: um).
std::optional<double> MillimetresPerUnit(double unit) {
  switch (static_cast<int>(unit)) {
    case 2: return 25.4;
    case 3: return 10.0;
    case 4: return 1.0;
    case 5: return 1e-3;
    default: return std::nullopt;
  }
}

void ReadExif(const Exiv2::ExifData& exif, ImageMetadata* metadata) {
  metadata->make = ExifText(exif, "Exif.Image.Make").value_or("");
  metadata->model = ExifText(exif, "Exif.Image.Model").value_or("");
  for (const char* key : {"Exif.Photo.DateTimeOriginal", "Exif.Image.DateTime"}) {
    if (metadata->timestamp) break;
    if (const auto text = ExifText(exif, key)) {
      try {
        metadata->timestamp = ParseDateTime(*text);
      } catch (const std::invalid_argument&) {
        // Cameras write "0000:00:00 00:00:00" when the clock was never set: no time then.
      }
    }
  }
  const auto lat = GpsAngle(exif, "Exif.GPSInfo.GPSLatitude", "Exif.GPSInfo.GPSLatitudeRef", 'S');
  const auto lon = GpsAngle(exif, "Exif.GPSInfo.GPSLongitude", "Exif.GPSInfo.GPSLongitudeRef", 'W');
  if (lat && lon && std::abs(*lat) <= 90 && std::abs(*lon) <= 180 && (*lat != 0 || *lon != 0)) {
    double altitude = ExifNumber(exif, "Exif.GPSInfo.GPSAltitude").value_or(0);
    const auto below = ExifNumber(exif, "Exif.GPSInfo.GPSAltitudeRef");
    if (below && *below == 1) altitude = -altitude;
    metadata->gps = GpsPosition{*lat, *lon, altitude};
  }
  if (const auto f = ExifNumber(exif, "Exif.Photo.FocalLength"); f && *f > 0) metadata->focal_mm = f;
  if (const auto f = ExifNumber(exif, "Exif.Photo.FocalLengthIn35mmFilm"); f && *f > 0) metadata->focal_35mm = f;
  const auto resolution = ExifNumber(exif, "Exif.Photo.FocalPlaneXResolution");
  const auto unit = MillimetresPerUnit(ExifNumber(exif, "Exif.Photo.FocalPlaneResolutionUnit").value_or(2));
  const double width = ExifNumber(exif, "Exif.Photo.PixelXDimension").value_or(metadata->width);
  if (resolution && *resolution > 0 && unit && width > 0) {
    const double sensor_width = width / *resolution * *unit;
    if (sensor_width > 0.5 && sensor_width < 100) metadata->sensor_width_mm = sensor_width;
  }
}

void ReadXmp(const Exiv2::XmpData& xmp, ImageMetadata* metadata) {
  if (xmp.empty()) return;
  struct AttitudeKeys {
    const char *roll, *pitch, *yaw;
  };
  // DJI gimbal (the camera's own attitude), then senseFly's aircraft IMU (camera body-fixed).
  for (const AttitudeKeys& keys :
       {AttitudeKeys{"Xmp.drone-dji.GimbalRollDegree", "Xmp.drone-dji.GimbalPitchDegree", "Xmp.drone-dji.GimbalYawDegree"},
        AttitudeKeys{"Xmp.sensefly.RollAngle", "Xmp.sensefly.PitchAngle", "Xmp.sensefly.Heading"}}) {
    const auto roll = XmpNumber(xmp, keys.roll), pitch = XmpNumber(xmp, keys.pitch), yaw = XmpNumber(xmp, keys.yaw);
    if (roll || pitch || yaw) {
      metadata->attitude_deg = Eigen::Vector3d(roll.value_or(0), pitch.value_or(0), yaw.value_or(0));
      return;
    }
  }
}

}  // namespace

ImageMetadata ReadImageMetadata(const std::filesystem::path& path) {
  InitializeExiv2();
  ImageMetadata metadata;
  try {
    Exiv2::Image::AutoPtr image = Exiv2::ImageFactory::open(path.string());
    G3AR_CHECK_ARG(image.get() != nullptr, "cannot open {}", path.string());
    image->readMetadata();
    metadata.width = image->pixelWidth();
    metadata.height = image->pixelHeight();
    ReadExif(image->exifData(), &metadata);
    ReadXmp(image->xmpData(), &metadata);
  } catch (const Exiv2::Error& error) {
    G3AR_THROW_RUNTIME("cannot read the metadata of {}: {}", path.string(), error.what());
  } catch (const std::invalid_argument& error) {
    G3AR_THROW_RUNTIME("cannot read the metadata of {}: {}", path.string(), error.what());
  }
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
