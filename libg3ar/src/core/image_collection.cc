#include "g3ar/core/image_collection.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <unordered_map>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/csv.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/image_metadata.h"

#include <fmt/ranges.h>

namespace g3ar {
namespace fs = std::filesystem;

namespace {

std::string ToLower(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return text;
}

// The image files under `root` with one of `extensions` (lower case), relative to it with '/',
// sorted.
std::vector<std::string> ImageFilesUnder(const fs::path& root, const std::vector<std::string>& extensions) {
  std::vector<std::string> names;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (!entry.is_regular_file()) continue;
    const std::string extension = ToLower(entry.path().extension().string());
    if (std::find(extensions.begin(), extensions.end(), extension) == extensions.end()) continue;
    // Lexically: the name under root a link has, not its target's (fs::relative resolves links).
    names.push_back(entry.path().lexically_relative(root).generic_string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

// The first `shown` of `items` for a message, then how many more.
std::string FirstFew(const std::vector<std::string>& items, const std::string& separator, size_t shown = 5) {
  shown = std::min(shown, items.size());
  std::string text = fmt::format("{}", fmt::join(items.begin(), items.begin() + static_cast<std::ptrdiff_t>(shown),
                                                 separator));
  if (items.size() > shown) text += fmt::format("{}and {} more", separator, items.size() - shown);
  return text;
}

// Days from 1970-01-01 to a proleptic Gregorian date.
int64_t DaysFromCivil(int64_t year, int64_t month, int64_t day) {
  year -= month <= 2;
  const int64_t era = (year >= 0 ? year : year - 399) / 400;
  const int64_t year_of_era = year - era * 400;
  const int64_t day_of_year = (153 * (month + (month > 2 ? -3 : 9)) + 2) / 5 + day - 1;
  const int64_t day_of_era = year_of_era * 365 + year_of_era / 4 - year_of_era / 100 + day_of_year;
  return era * 146097 + day_of_era - 719468;
}

// Inverse of DaysFromCivil.
void CivilFromDays(int64_t days, int* year, int* month, int* day) {
  days += 719468;
  const int64_t era = (days >= 0 ? days : days - 146096) / 146097;
  const int64_t day_of_era = days - era * 146097;
  const int64_t year_of_era =
      (day_of_era - day_of_era / 1460 + day_of_era / 36524 - day_of_era / 146096) / 365;
  const int64_t day_of_year = day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
  const int64_t mp = (5 * day_of_year + 2) / 153;
  *day = static_cast<int>(day_of_year - (153 * mp + 2) / 5 + 1);
  *month = static_cast<int>(mp < 10 ? mp + 3 : mp - 9);
  *year = static_cast<int>(year_of_era + era * 400 + (*month <= 2));
}

double ParseNumber(const std::string& text, const std::string& column, size_t line) {
  size_t consumed = 0;
  double value = 0;
  try {
    value = std::stod(text, &consumed);
  } catch (const std::exception&) {
    consumed = 0;
  }
  G3AR_CHECK_ARG(consumed == text.size() && !text.empty(),
                 "manifest line {}: column '{}' holds '{}', which is not a number", line, column,
                 text);
  G3AR_CHECK_ARG(std::isfinite(value), "manifest line {}: column '{}' is not finite ('{}')", line,
                 column, text);
  return value;
}

void CheckFilesExist(const std::vector<ImageInfo>& images, const fs::path& root) {
  std::vector<std::string> missing;
  for (const ImageInfo& image : images) {
    if (!fs::is_regular_file(root / image.name)) missing.push_back(image.name);
  }
  if (missing.empty()) return;
  std::string listed;
  for (size_t i = 0; i < std::min<size_t>(missing.size(), 5); ++i) {
    listed += (i ? ", " : "") + missing[i];
  }
  G3AR_THROW_ARG("{} of {} images are missing under {}: {}{}", missing.size(),
                 images.size(), root.string(), listed, missing.size() > 5 ? ", ..." : "");
}

}  // namespace

double ParseDateTime(const std::string& text) {
  int year = 0, month = 0, day = 0, hour = 0, minute = 0;
  double second = 0;
  char date_sep1 = 0, date_sep2 = 0, time_sep = 0;
  int consumed = 0;
  const int fields = std::sscanf(text.c_str(), "%4d%c%2d%c%2d%c%2d:%2d:%lf%n", &year, &date_sep1,
                                 &month, &date_sep2, &day, &time_sep, &hour, &minute, &second,
                                 &consumed);
  const bool separators_ok = date_sep1 == date_sep2 && (date_sep1 == '-' || date_sep1 == ':') &&
                             (time_sep == 'T' || time_sep == ' ');
  G3AR_CHECK_ARG(fields == 9 && separators_ok,
                 "'{}' is not a date-time (expected 2024-05-01T10:20:30[.f][Z|+hh:mm])", text);
  G3AR_CHECK_ARG(month >= 1 && month <= 12 && day >= 1 && day <= 31 && hour < 24 && minute < 60 &&
                     second < 61,
                 "date-time '{}' has a field out of range", text);
  double offset_seconds = 0;
  const std::string zone = text.substr(consumed);
  if (!zone.empty() && zone != "Z") {
    int zone_hours = 0, zone_minutes = 0;
    char sign = 0;
    const int zone_fields = std::sscanf(zone.c_str(), "%c%2d:%2d", &sign, &zone_hours, &zone_minutes);
    G3AR_CHECK_ARG(zone_fields >= 2 && (sign == '+' || sign == '-'),
                   "date-time '{}' has an unreadable time zone '{}'", text, zone);
    offset_seconds = (sign == '+' ? 1 : -1) * (zone_hours * 3600.0 + zone_minutes * 60.0);
  }
  const int64_t days = DaysFromCivil(year, month, day);
  return days * 86400.0 + hour * 3600.0 + minute * 60.0 + second - offset_seconds;
}

std::string FormatDateTime(double seconds_since_epoch) {
  G3AR_CHECK_ARG(std::isfinite(seconds_since_epoch), "timestamp must be finite");
  const int64_t microseconds = static_cast<int64_t>(std::llround(seconds_since_epoch * 1e6));
  int64_t days = microseconds / 86400000000LL;
  int64_t rest = microseconds % 86400000000LL;
  if (rest < 0) {
    rest += 86400000000LL;
    --days;
  }
  int year = 0, month = 0, day = 0;
  CivilFromDays(days, &year, &month, &day);
  const int64_t seconds = rest / 1000000;
  return fmt::format("{:04d}-{:02d}-{:02d}T{:02d}:{:02d}:{:02d}.{:06d}Z", year, month, day,
                     seconds / 3600, (seconds / 60) % 60, seconds % 60, rest % 1000000);
}

void ImageCollectionOptions::Check() const {
  G3AR_CHECK_ARG(!extensions.empty(), "ImageCollectionOptions.extensions must not be empty");
}

ImageCollection ImageCollection::FromFolders(const fs::path& images_root,
                                             const ImageCollectionOptions& options) {
  options.Check();
  G3AR_CHECK_ARG(fs::is_directory(images_root), "image folder {} does not exist",
                 images_root.string());
  std::map<std::string, std::vector<std::string>> files_by_folder;
  for (const std::string& name : ImageFilesUnder(images_root, options.extensions)) {
    files_by_folder[fs::path(name).parent_path().generic_string()].push_back(name);
  }
  G3AR_CHECK_ARG(!files_by_folder.empty(), "no images ({}...) found under {}",
                 options.extensions.front(), images_root.string());
  std::vector<ImageInfo> images;
  std::vector<std::string> sequence_names;
  for (auto& [folder, files] : files_by_folder) {
    std::sort(files.begin(), files.end());
    const sequence_t sequence_id = static_cast<sequence_t>(sequence_names.size());
    sequence_names.push_back(folder.empty() ? "." : folder);
    for (size_t frame = 0; frame < files.size(); ++frame) {
      ImageInfo image;
      image.name = files[frame];
      image.sequence_id = sequence_id;
      image.frame = static_cast<int>(frame);
      images.push_back(std::move(image));
    }
  }
  return Make(images_root, std::move(images), std::move(sequence_names), &options);
}

ImageCollection ImageCollection::FromManifest(const fs::path& manifest_csv,
                                              const fs::path& images_root,
                                              const ImageCollectionOptions& options) {
  options.Check();
  const CsvTable table = ReadCsv(manifest_csv);
  const auto column = [&](const std::string& name) -> std::optional<size_t> {
    const auto it = std::find(table.header.begin(), table.header.end(), name);
    if (it == table.header.end()) return std::nullopt;
    return static_cast<size_t>(it - table.header.begin());
  };
  const auto file_column = column("file");
  G3AR_CHECK_ARG(file_column.has_value(), "manifest {} has no 'file' column (header: {})",
                 manifest_csv.string(), fmt::join(table.header, ","));
  G3AR_CHECK_ARG(!table.rows.empty(), "manifest {} lists no images", manifest_csv.string());

  std::vector<ImageInfo> images;
  std::vector<std::string> sequence_names;
  std::unordered_map<std::string, sequence_t> sequence_by_name;
  std::unordered_map<sequence_t, int> next_frame;
  std::set<std::string> seen_files;
  const auto frame_column = column("frame");

  for (size_t row_index = 0; row_index < table.rows.size(); ++row_index) {
    const std::vector<std::string>& row = table.rows[row_index];
    const size_t line = table.row_lines[row_index];
    const auto cell = [&](const std::string& name) -> std::optional<std::string> {
      const auto index = column(name);
      if (!index || row[*index].empty()) return std::nullopt;
      return row[*index];
    };
    const auto number = [&](const std::string& name) -> std::optional<double> {
      const auto text = cell(name);
      if (!text) return std::nullopt;
      return ParseNumber(*text, name, line);
    };

    ImageInfo image;
    image.name = row[*file_column];
    G3AR_CHECK_ARG(!image.name.empty(), "manifest line {}: empty 'file'", line);
    // Names become paths under images/ and the workspace (features/KEY/NAME.g3f): none may lead
    // outside them.
    const fs::path name_path(image.name);
    G3AR_CHECK_ARG(name_path.is_relative() && std::none_of(name_path.begin(), name_path.end(),
                                                           [](const fs::path& part) { return part == ".."; }),
                   "manifest line {}: '{}' is not a path inside images/ (absolute, or with '..')", line, image.name);
    G3AR_CHECK_ARG(seen_files.insert(image.name).second, "manifest line {}: '{}' is listed twice",
                   line, image.name);
    std::string sequence_name = cell("sequence").value_or(
        fs::path(image.name).parent_path().generic_string());
    if (sequence_name.empty()) sequence_name = ".";
    const auto [it, inserted] = sequence_by_name.emplace(
        sequence_name, static_cast<sequence_t>(sequence_names.size()));
    if (inserted) sequence_names.push_back(sequence_name);
    image.sequence_id = it->second;
    if (frame_column && !row[*frame_column].empty()) {
      const double frame = ParseNumber(row[*frame_column], "frame", line);
      // Below INT_MAX, so that the cast is defined and the next frame (frame + 1) fits.
      G3AR_CHECK_ARG(frame == std::floor(frame) && frame >= 0 && frame < std::numeric_limits<int>::max(),
                     "manifest line {}: frame must be a non-negative integer below {}, got '{}'", line,
                     std::numeric_limits<int>::max(), row[*frame_column]);
      image.frame = static_cast<int>(frame);
    } else {
      image.frame = next_frame[image.sequence_id];
      image.has_frame = false;
    }
    next_frame[image.sequence_id] = std::max(next_frame[image.sequence_id], image.frame + 1);

    if (const auto datetime = cell("datetime")) {
      try {
        image.timestamp = ParseDateTime(*datetime);
      } catch (const std::invalid_argument& error) {
        G3AR_THROW_ARG("manifest line {}: {}", line, error.what());
      }
    }
    const auto lat = number("lat"), lon = number("lon"), alt = number("alt");
    if (lat || lon) {
      G3AR_CHECK_ARG(lat && lon, "manifest line {}: GPS needs both lat and lon", line);
      G3AR_CHECK_ARG(std::abs(*lat) <= 90 && std::abs(*lon) <= 180,
                     "manifest line {}: lat/lon ({}, {}) out of range", line, *lat, *lon);
      image.gps = GpsPosition{*lat, *lon, alt.value_or(0.0)};
    }
    image.intrinsics.fx = number("fx");
    image.intrinsics.fy = number("fy");
    image.intrinsics.cx = number("cx");
    image.intrinsics.cy = number("cy");
    if (image.intrinsics.fx && !image.intrinsics.fy) image.intrinsics.fy = image.intrinsics.fx;
    G3AR_CHECK_ARG(!image.intrinsics.fx || *image.intrinsics.fx > 0,
                   "manifest line {}: fx must be positive", line);
    image.intrinsics.focal_mm = number("focal_mm");
    image.intrinsics.focal_35mm = number("focal_35mm");
    image.intrinsics.sensor_width_mm = number("sensor_width_mm");
    const auto roll = number("roll_deg"), pitch = number("pitch_deg"), yaw = number("yaw_deg");
    if (roll || pitch || yaw) {
      image.attitude_deg = Eigen::Vector3d(roll.value_or(0), pitch.value_or(0), yaw.value_or(0));
    }
    images.push_back(std::move(image));
  }

  return Make(images_root, std::move(images), std::move(sequence_names), &options);
}

ImageCollection ImageCollection::FromDataset(const fs::path& dataset_root,
                                             const ImageCollectionOptions& options) {
  const fs::path images_root = dataset_root / "images";
  G3AR_CHECK_ARG(fs::is_directory(images_root), "dataset {} has no images/ folder",
                 dataset_root.string());
  const fs::path manifest = dataset_root / "metadata.csv";
  if (!fs::is_regular_file(manifest)) return FromFolders(images_root, options);
  ImageCollection images = FromManifest(manifest, images_root, options);
  // Photos the manifest does not list are left out: said so, since a row lost in an edit would
  // otherwise lose its photo without a word.
  std::vector<std::string> unlisted;
  for (const std::string& name : ImageFilesUnder(images_root, options.extensions)) {
    if (!images.FindImage(name)) unlisted.push_back(name);
  }
  if (!unlisted.empty()) {
    LogWarning("left out, not in {}: {} image file(s) under {}: {}", manifest.filename().string(), unlisted.size(),
               images_root.string(), FirstFew(unlisted, ", "));
  }
  return images;
}

ImageCollection ImageCollection::FromImages(std::vector<ImageInfo> images,
                                            std::vector<std::string> sequence_names,
                                            fs::path images_root) {
  for (const ImageInfo& image : images) {
    G3AR_CHECK_ARG(image.sequence_id < sequence_names.size(),
                   "image '{}' has sequence id {} but only {} sequences are named", image.name,
                   image.sequence_id, sequence_names.size());
  }
  return Make(std::move(images_root), std::move(images), std::move(sequence_names), nullptr);
}

ImageCollection ImageCollection::Make(fs::path images_root, std::vector<ImageInfo> images,
                                      std::vector<std::string> sequence_names, const ImageCollectionOptions* options) {
  ImageCollection collection;
  collection.images_root_ = std::move(images_root);
  collection.images_ = std::move(images);
  collection.sequence_names_ = std::move(sequence_names);
  collection.Finalize(options);
  return collection;
}

void ImageCollection::Finalize(const ImageCollectionOptions* options) {
  std::stable_sort(images_.begin(), images_.end(), [](const ImageInfo& a, const ImageInfo& b) {
    if (a.sequence_id != b.sequence_id) return a.sequence_id < b.sequence_id;
    if (a.frame != b.frame) return a.frame < b.frame;
    return a.name < b.name;
  });
  image_by_name_.clear();
  sequence_images_.assign(sequence_names_.size(), {});
  for (size_t index = 0; index < images_.size(); ++index) {
    ImageInfo& image = images_[index];
    image.image_id = static_cast<image_t>(index);
    G3AR_CHECK_ARG(image_by_name_.emplace(image.name, image.image_id).second,
                   "image '{}' appears twice in the collection", image.name);
    sequence_images_[image.sequence_id].push_back(image.image_id);
  }
  for (size_t sequence = 0; sequence < sequence_images_.size(); ++sequence) {
    const auto& ids = sequence_images_[sequence];
    for (size_t k = 1; k < ids.size(); ++k) {
      G3AR_CHECK_ARG(images_[ids[k]].frame != images_[ids[k - 1]].frame,
                     "sequence '{}' has two images with frame {}: '{}' and '{}'",
                     sequence_names_[sequence], images_[ids[k]].frame, images_[ids[k - 1]].name,
                     images_[ids[k]].name);
    }
  }
  if (options != nullptr && options->require_files) CheckFilesExist(images_, images_root_);
  if (options != nullptr && options->read_metadata) {
    for (ImageInfo& image : images_) {
      const fs::path path = images_root_ / image.name;
      std::error_code error;
      if (!fs::is_regular_file(path, error)) continue;
      try {
        FillFromMetadata(ReadImageMetadata(path), &image);
      } catch (const std::runtime_error&) {
        // Unreadable metadata: the image keeps the manifest's values; a damaged file is reported
        // by the stage that decodes it.
      }
    }
  }
  if (options != nullptr) DropImplausibleGps(&images_);
}

size_t DropImplausibleGps(std::vector<ImageInfo>* images) {
  std::vector<double> latitudes, longitudes, altitudes;
  const auto valid = [](const GpsPosition& gps) {
    return std::isfinite(gps.latitude) && std::isfinite(gps.longitude) && std::isfinite(gps.altitude) &&
           std::abs(gps.latitude) <= 90 && std::abs(gps.longitude) <= 180 && gps.altitude >= kMinGpsAltitude &&
           gps.altitude <= kMaxGpsAltitude;
  };
  for (const ImageInfo& image : *images) {
    if (!image.gps || !valid(*image.gps)) continue;
    latitudes.push_back(image.gps->latitude);
    longitudes.push_back(image.gps->longitude);
    altitudes.push_back(image.gps->altitude);
  }
  const auto median = [](std::vector<double> values) {
    std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2), values.end());
    return values[values.size() / 2];
  };
  const bool any = !latitudes.empty();
  const double lat0 = any ? median(latitudes) : 0, lon0 = any ? median(longitudes) : 0,
               alt0 = any ? median(altitudes) : 0;
  std::vector<std::string> dropped;
  for (ImageInfo& image : *images) {
    if (!image.gps) continue;
    const GpsPosition& gps = *image.gps;
    std::string reason;
    if (!valid(gps)) {
      reason = fmt::format("{}, {}, {} m", gps.latitude, gps.longitude, gps.altitude);
    } else {
      // Equirectangular distance to the median position: far enough from any survey's extent.
      const double north = (gps.latitude - lat0) * kMetresPerDegree;
      double east_degrees = std::abs(gps.longitude - lon0);
      east_degrees = std::min(east_degrees, 360.0 - east_degrees);
      const double east = east_degrees * kMetresPerDegree * std::cos(lat0 * M_PI / 180.0);
      const double distance = std::hypot(north, east);
      if (distance > kMaxGpsDistanceFromMedian) {
        reason = fmt::format("{:.0f} km from the others' median position", distance / 1000.0);
      } else if (std::abs(gps.altitude - alt0) > kMaxGpsAltitudeFromMedian) {
        reason = fmt::format("altitude {} m, the others' median {:.1f} m", gps.altitude, alt0);
      }
    }
    if (reason.empty()) continue;
    dropped.push_back(fmt::format("{} ({})", image.name, reason));
    image.gps.reset();
  }
  if (!dropped.empty()) {
    LogWarning("GPS of {} of {} images is implausible and not used (the images are reconstructed without it): {}",
               dropped.size(), images->size(), FirstFew(dropped, "; "));
  }
  return dropped.size();
}

const ImageInfo& ImageCollection::Image(image_t image_id) const {
  G3AR_CHECK_ARG(image_id < images_.size(), "image id {} out of range (collection has {})",
                 image_id, images_.size());
  return images_[image_id];
}

std::string ImageCollection::Label(image_t image_id) const {
  return image_id < images_.size() ? fmt::format("{} ({})", image_id, images_[image_id].name)
                                   : fmt::format("{}", image_id);
}

const std::vector<image_t>& ImageCollection::SequenceImages(sequence_t sequence_id) const {
  G3AR_CHECK_ARG(sequence_id < sequence_images_.size(),
                 "sequence id {} out of range (collection has {})", sequence_id,
                 sequence_images_.size());
  return sequence_images_[sequence_id];
}

std::optional<image_t> ImageCollection::FindImage(const std::string& name) const {
  const auto it = image_by_name_.find(name);
  if (it == image_by_name_.end()) return std::nullopt;
  return it->second;
}

std::string ImageCollection::ManifestText() const {
  const std::vector<std::string> header = {
      "file",    "sequence", "frame",           "datetime", "lat",      "lon",
      "alt",     "fx",       "fy",              "cx",       "cy",       "focal_mm",
      "focal_35mm", "sensor_width_mm", "roll_deg", "pitch_deg", "yaw_deg"};
  const auto optional_number = [](const std::optional<double>& value) {
    return value ? fmt::format("{:.17g}", *value) : std::string();
  };
  std::vector<std::vector<std::string>> rows;
  for (const ImageInfo& image : images_) {
    std::vector<std::string> row = {image.name, sequence_names_[image.sequence_id],
                                    image.has_frame ? std::to_string(image.frame) : ""};
    row.push_back(image.timestamp ? FormatDateTime(*image.timestamp) : "");
    for (const auto& value :
         {image.gps ? std::optional<double>(image.gps->latitude) : std::nullopt,
          image.gps ? std::optional<double>(image.gps->longitude) : std::nullopt,
          image.gps ? std::optional<double>(image.gps->altitude) : std::nullopt,
          image.intrinsics.fx, image.intrinsics.fy, image.intrinsics.cx, image.intrinsics.cy,
          image.intrinsics.focal_mm, image.intrinsics.focal_35mm,
          image.intrinsics.sensor_width_mm,
          image.attitude_deg ? std::optional<double>((*image.attitude_deg)[0]) : std::nullopt,
          image.attitude_deg ? std::optional<double>((*image.attitude_deg)[1]) : std::nullopt,
          image.attitude_deg ? std::optional<double>((*image.attitude_deg)[2]) : std::nullopt}) {
      row.push_back(optional_number(value));
    }
    rows.push_back(std::move(row));
  }
  return FormatCsv(header, rows);
}

void ImageCollection::WriteManifest(const fs::path& manifest_csv) const { WriteFileAtomically(manifest_csv, ManifestText()); }

Eigen::Vector3d EnuOriginOf(const ImageCollection& images) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  size_t count = 0;
  for (const ImageInfo& image : images.images()) {
    if (!image.gps) continue;
    sum += Eigen::Vector3d(image.gps->latitude, image.gps->longitude, image.gps->altitude);
    ++count;
  }
  G3AR_CHECK_ARG(count > 0, "no image of the collection has a GPS position");
  return sum / static_cast<double>(count);
}

}  // namespace g3ar
