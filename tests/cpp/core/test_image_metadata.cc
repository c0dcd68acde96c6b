// EXIF/XMP through exiv2 on the real photos of ../shared/data, and the collection filling what
// the manifest leaves empty.
#include <fstream>

#include <catch2/catch.hpp>

#include "g3ar/core/image_metadata.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

namespace {
const fs::path kSharedData = G3AR_SHARED_DATA_DIR;
}

TEST_CASE("EXIF and XMP of a senseFly photo: time, GPS, focal length, sensor width, attitude") {
  const fs::path photo = kSharedData / "odm_seneca" / "images" / "IMG_0447.jpg";
  if (!fs::exists(photo)) {
    WARN("shared data not found at " << kSharedData);
    return;
  }
  const ImageMetadata m = ReadImageMetadata(photo);
  REQUIRE(m.width == 1800);
  REQUIRE(m.height == 1350);
  REQUIRE(m.make == "Canon");
  REQUIRE(m.model == "Canon PowerShot ELPH 300 HS");
  REQUIRE(m.focal_mm == Approx(4.3));
  REQUIRE(!m.focal_35mm.has_value());
  // FocalPlaneXResolution 450000/61 px per inch over the 1800 stored pixels.
  REQUIRE(m.sensor_width_mm.value() == Approx(1800.0 / (450000.0 / 61.0) * 25.4));
  REQUIRE(m.timestamp.value() == Approx(ParseDateTime("2013-06-04T13:37:35")));
  // The manifest (written from the same EXIF) agrees on the position.
  REQUIRE(m.gps->latitude == Approx(41.0347606).margin(1e-6));
  REQUIRE(m.gps->longitude == Approx(-83.3054654).margin(1e-6));
  REQUIRE(m.gps->altitude == Approx(456389.0 / 1608.0));
  REQUIRE(m.attitude_deg.value().x() == Approx(-2.652293205));   // senseFly RollAngle
  REQUIRE(m.attitude_deg.value().y() == Approx(-1.403483152));   // PitchAngle
  REQUIRE(m.attitude_deg.value().z() == Approx(30.43862915));    // Heading
}

TEST_CASE("DJI photo: 35 mm equivalent focal length and gimbal attitude from XMP") {
  const fs::path photo = kSharedData / "brighton_beach" / "images" / "DJI_0018.JPG";
  if (!fs::exists(photo)) {
    WARN("shared data not found at " << kSharedData);
    return;
  }
  const ImageMetadata m = ReadImageMetadata(photo);
  REQUIRE(m.make == "DJI");
  REQUIRE(m.focal_35mm == Approx(20));
  REQUIRE(m.focal_mm == Approx(3.6));
  REQUIRE(m.attitude_deg.value().y() == Approx(-89.9));  // gimbal pitch: nadir
  REQUIRE(m.attitude_deg.value().z() == Approx(45.0));
  REQUIRE(m.gps->latitude == Approx(46.8426070833).margin(1e-7));
}

TEST_CASE("a collection fills what its manifest leaves empty from the photos, and keeps the rest") {
  const fs::path source = kSharedData / "odm_seneca" / "images";
  if (!fs::exists(source)) {
    WARN("shared data not found at " << kSharedData);
    return;
  }
  const fs::path root = testing::FreshTempDir("metadata_manifest");
  fs::create_directories(root / "images");
  fs::copy_file(source / "IMG_0447.jpg", root / "images" / "a.jpg");
  fs::copy_file(source / "IMG_0448.jpg", root / "images" / "b.jpg");
  std::ofstream(root / "metadata.csv") << "file,lat,lon,focal_mm\na.jpg,10,20,5.0\nb.jpg,,,\n";
  const ImageCollection images = ImageCollection::FromDataset(root);
  const ImageInfo& a = images.Image(*images.FindImage("a.jpg"));
  const ImageInfo& b = images.Image(*images.FindImage("b.jpg"));
  REQUIRE(a.gps->latitude == 10);                      // the manifest wins
  REQUIRE(a.intrinsics.focal_mm == 5.0);
  REQUIRE(a.intrinsics.sensor_width_mm.has_value());   // filled from EXIF
  REQUIRE(b.gps->latitude == Approx(41.03).margin(0.01));  // filled from EXIF
  REQUIRE(b.intrinsics.focal_mm == Approx(4.3));
  REQUIRE(b.attitude_deg.has_value());
  REQUIRE(b.timestamp.has_value());
  ImageCollectionOptions off;
  off.read_metadata = false;
  const ImageCollection bare = ImageCollection::FromDataset(root, off);
  REQUIRE(!bare.Image(*bare.FindImage("b.jpg")).gps.has_value());
  // A file that is not an image: a clear error from the reader, and the collection keeps going.
  std::ofstream(root / "images" / "c.jpg") << "not a jpeg";
  REQUIRE_THROWS_WITH(ReadImageMetadata(root / "images" / "c.jpg"), Catch::Contains("c.jpg"));
  REQUIRE(ImageCollection::FromFolders(root / "images").NumImages() == 3);
}
