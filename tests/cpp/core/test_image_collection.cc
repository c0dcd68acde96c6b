#include <fstream>

#include <catch2/catch.hpp>

#include "g3ar/core/csv.h"
#include "g3ar/core/image_collection.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

void Touch(const fs::path& path) {
  fs::create_directories(path.parent_path());
  std::ofstream(path) << "x";
}

void WriteText(const fs::path& path, const std::string& text) { std::ofstream(path) << text; }

}  // namespace

TEST_CASE("ImageCollection from folders: one flight per subfolder, frames in name order") {
  const fs::path root = testing::FreshTempDir("folders");
  for (const char* name : {"flight_b/002.jpg", "flight_b/001.JPG", "flight_a/010.png",
                           "flight_a/009.png", "flight_a/notes.txt"}) {
    Touch(root / "images" / name);
  }
  const ImageCollection collection = ImageCollection::FromDataset(root);
  REQUIRE(collection.NumImages() == 4);
  REQUIRE(collection.NumSequences() == 2);
  REQUIRE(collection.sequence_names()[0] == "flight_a");
  REQUIRE(collection.Image(0).name == "flight_a/009.png");
  REQUIRE(collection.Image(1).frame == 1);
  REQUIRE(collection.SequenceImages(1).size() == 2);
  REQUIRE(collection.Image(collection.SequenceImages(1)[0]).name == "flight_b/001.JPG");
  REQUIRE(collection.FindImage("flight_b/002.jpg").value() == 3);
  REQUIRE_FALSE(collection.FindImage("flight_a/notes.txt").has_value());
  // How logs and reports name an image: id and file name; an unknown id alone.
  CHECK(collection.Label(3) == "3 (flight_b/002.jpg)");
  CHECK(collection.Label(4) == "4");
  // Images that are links to files elsewhere (a subset of a survey) are named as the links are.
  const fs::path subset = testing::FreshTempDir("folders_linked");
  fs::create_directories(subset / "images" / "flight_b");
  fs::create_symlink(root / "images" / "flight_b" / "002.jpg", subset / "images" / "flight_b" / "two.jpg");
  const ImageCollection linked = ImageCollection::FromDataset(subset);
  REQUIRE(linked.NumImages() == 1);
  REQUIRE(linked.Image(0).name == "flight_b/two.jpg");
}

TEST_CASE("ImageCollection from a manifest: every known column, round trip") {
  const fs::path root = testing::FreshTempDir("manifest");
  for (const char* name : {"a/1.jpg", "a/2.jpg", "b/1.jpg"}) Touch(root / "images" / name);
  WriteText(root / "metadata.csv",
            "\xEF\xBB\xBF" "file,sequence,frame,datetime,lat,lon,alt,fx,fy,cx,cy,focal_mm,extra,yaw_deg\r\n"
            "a/2.jpg,north,5,2024-05-01T10:20:31.5Z,46.5,6.5,412.25,1200,1201,800,600,8.8,zz,90\r\n"
            "b/1.jpg,south,0,2024-05-01 12:00:00+02:00,,,,,,,,,,\r\n"
            "\"a/1.jpg\",north,4,,46.4,6.4,,,,,,,\"quoted, comma\",\r\n");
  const ImageCollection collection = ImageCollection::FromDataset(root);
  REQUIRE(collection.NumImages() == 3);
  REQUIRE(collection.sequence_names() == std::vector<std::string>{"north", "south"});
  const ImageInfo& first = collection.Image(0);
  REQUIRE(first.name == "a/1.jpg");
  REQUIRE(first.frame == 4);
  REQUIRE(first.gps->latitude == 46.4);
  REQUIRE(first.gps->altitude == 0.0);
  const ImageInfo& second = collection.Image(1);
  REQUIRE(second.timestamp.value() == Approx(1714558831.5).margin(1e-6));
  REQUIRE(second.intrinsics.fy.value() == 1201);
  REQUIRE(second.intrinsics.focal_mm.value() == 8.8);
  REQUIRE((*second.attitude_deg)[2] == 90);
  REQUIRE(collection.Image(2).timestamp.value() == Approx(1714557600.0));

  WriteText(root / "copy.csv", "");
  collection.WriteManifest(root / "copy.csv");
  const ImageCollection again = ImageCollection::FromManifest(root / "copy.csv", root / "images");
  REQUIRE(again.NumImages() == collection.NumImages());
  for (image_t id = 0; id < collection.NumImages(); ++id) {
    const ImageInfo& a = collection.Image(id);
    const ImageInfo& b = again.Image(id);
    REQUIRE(a.name == b.name);
    REQUIRE(a.sequence_id == b.sequence_id);
    REQUIRE(a.frame == b.frame);
    REQUIRE(a.timestamp.has_value() == b.timestamp.has_value());
    if (a.timestamp) REQUIRE(*a.timestamp == Approx(*b.timestamp).margin(1e-6));
    REQUIRE(a.gps.has_value() == b.gps.has_value());
    if (a.gps) {
      REQUIRE(a.gps->latitude == b.gps->latitude);
      REQUIRE(a.gps->longitude == b.gps->longitude);
      REQUIRE(a.gps->altitude == b.gps->altitude);
    }
    REQUIRE(a.intrinsics.fx == b.intrinsics.fx);
    REQUIRE(a.intrinsics.fy == b.intrinsics.fy);
    REQUIRE(a.intrinsics.cx == b.intrinsics.cx);
    REQUIRE(a.intrinsics.cy == b.intrinsics.cy);
    REQUIRE(a.intrinsics.focal_mm == b.intrinsics.focal_mm);
    REQUIRE(a.attitude_deg.has_value() == b.attitude_deg.has_value());
  }
}

TEST_CASE("ImageCollection manifest errors are clear") {
  const fs::path root = testing::FreshTempDir("manifest_errors");
  Touch(root / "images" / "a.jpg");
  const fs::path csv = root / "m.csv";
  WriteText(csv, "name\na.jpg\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("no 'file' column"));
  WriteText(csv, "file,lat,lon\na.jpg,north,6\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"),
                      Contains("line 2: column 'lat' holds 'north'"));
  WriteText(csv, "file,lat,lon\na.jpg,nan,6\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("not finite"));
  WriteText(csv, "file,lat\na.jpg,46\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("both lat and lon"));
  // A name from the manifest never leads outside images/ (nor, as a feature file, outside the
  // workspace).
  WriteText(csv, "file\n../../etc/cron.d/x.jpg\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("not a path inside images/"));
  WriteText(csv, "file\n/tmp/x.jpg\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("line 2: '/tmp/x.jpg'"));
  WriteText(csv, "file\na.jpg\nmissing.jpg\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"),
                      Contains("1 of 2 images are missing") && Contains("missing.jpg"));
  WriteText(csv, "file\na.jpg\na.jpg\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("listed twice"));
  WriteText(csv, "file,frame\na.jpg,1\nb.jpg,1\n");
  Touch(root / "images" / "b.jpg");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("two images with frame 1"));
  // A frame beyond int (found by fuzzing: 4.5e15 was cast to int, undefined behaviour), and
  // INT_MAX itself, whose next frame would overflow.
  WriteText(csv, "file,frame\na.jpg,4500740000000000\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"),
                      Contains("line 2: frame must be a non-negative integer below 2147483647"));
  WriteText(csv, "file,frame\na.jpg,2147483647\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("below 2147483647"));
  WriteText(csv, "file,frame\na.jpg,2147483646\n");
  REQUIRE(ImageCollection::FromManifest(csv, root / "images").Image(0).frame == 2147483646);
  WriteText(csv, "file,frame\na.jpg,1,2\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("3 cells"));
  WriteText(csv, "file,datetime\na.jpg,yesterday\n");
  REQUIRE_THROWS_WITH(ImageCollection::FromManifest(csv, root / "images"), Contains("not a date-time"));
  REQUIRE_THROWS_WITH(ImageCollection::FromDataset(root / "nothing"), Contains("no images/ folder"));
}

TEST_CASE("date-times parse in UTC and format back") {
  REQUIRE(ParseDateTime("1970-01-01T00:00:00Z") == 0.0);
  REQUIRE(ParseDateTime("2000:01:01 00:00:00") == 946684800.0);
  REQUIRE(ParseDateTime("2000-01-01T01:00:00+01:00") == 946684800.0);
  REQUIRE(FormatDateTime(946684800.25) == "2000-01-01T00:00:00.250000Z");
  REQUIRE(ParseDateTime(FormatDateTime(1714558831.123456)) == Approx(1714558831.123456).margin(1e-6));
}

TEST_CASE("CSV quoting round trip") {
  const fs::path root = testing::FreshTempDir("csv");
  WriteCsv(root / "t.csv", {"a", "b"}, {{"x,y", "say \"hi\""}, {"", "line\nbreak"}});
  const CsvTable table = ReadCsv(root / "t.csv");
  REQUIRE(table.rows.size() == 2);
  REQUIRE(table.rows[0][0] == "x,y");
  REQUIRE(table.rows[0][1] == "say \"hi\"");
  REQUIRE(table.rows[1][1] == "line\nbreak");
  REQUIRE_THROWS_WITH(ParseCsv("a\n\"open", "t"), Contains("unterminated"));
}

TEST_CASE("implausible GPS is dropped with a warning naming the files, the rest kept") {
  const fs::path root = testing::FreshTempDir("manifest_gps");
  const fs::path csv = root / "m.csv";
  // Five photos of one survey near Zurich, one at "null island", one 1e7 m high, one whose
  // altitude is 9 km off the others'.
  WriteText(csv,
            "file,lat,lon,alt\n"
            "a.jpg,47.3770,8.5410,520\n"
            "b.jpg,47.3771,8.5412,521\n"
            "c.jpg,47.3772,8.5414,519\n"
            "d.jpg,47.3773,8.5416,522\n"
            "e.jpg,47.3774,8.5418,520\n"
            "zero.jpg,0,0,0\n"
            "high.jpg,47.3775,8.5420,10000000\n"
            "off.jpg,47.3776,8.5422,9520\n");
  ImageCollectionOptions options;
  options.require_files = false;
  options.read_metadata = false;
  const ImageCollection images = ImageCollection::FromManifest(csv, root / "images", options);
  for (const std::string name : {"a.jpg", "b.jpg", "c.jpg", "d.jpg", "e.jpg"}) {
    REQUIRE(images.Image(*images.FindImage(name)).gps.has_value());
  }
  for (const std::string name : {"zero.jpg", "high.jpg", "off.jpg"}) {
    INFO(name);
    REQUIRE_FALSE(images.Image(*images.FindImage(name)).gps.has_value());
  }
  REQUIRE(images.Image(*images.FindImage("a.jpg")).gps->altitude == 520);
  // The origin of the local frame stays at the survey.
  REQUIRE(std::abs(EnuOriginOf(images).z() - 520.4) < 1e-9);
  // The filter itself, on images made in code (which FromImages leaves as they are).
  std::vector<ImageInfo> raw = testing::OneFlightImages(2);
  raw[0].gps = GpsPosition{47.0, 8.0, 500.0};
  raw[1].gps = GpsPosition{47.0, 8.0, 1e7};
  REQUIRE(DropImplausibleGps(&raw) == 1);
  REQUIRE_FALSE(raw[1].gps.has_value());
}
