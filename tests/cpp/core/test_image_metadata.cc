// EXIF/XMP on the real photos of ../shared/data and on JPEG, PNG and TIFF files built here
// (either byte order, XMP attributes and elements, damaged and hostile blocks), and the
// collection filling what the manifest leaves empty.
#include <cmath>
#include <cstdint>
#include <fstream>
#include <initializer_list>
#include <string>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include "g3ar/core/binary_io.h"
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

namespace {

// TIFF field types and the tags the tests write (TIFF 6.0, EXIF 2.32).
enum : uint16_t { kByte = 1, kAscii = 2, kShort = 3, kLong = 4, kRational = 5, kSRational = 10 };
enum Ifd { kImage, kExif, kGps };

// A TIFF structure (the EXIF payload of a JPEG's APP1 after "Exif\0\0", a PNG's eXIf chunk, a
// .tif file) written entry by entry in either byte order: IFD0 at offset 8, then the Exif and
// GPS IFDs IFD0 points to (when they have entries), then the values longer than 4 bytes.
class TiffBuilder {
 public:
  explicit TiffBuilder(bool big_endian) : big_endian_(big_endian) {}

  // An entry whose value is `value` (bytes in the file's order), put where its size says.
  void Add(Ifd ifd, uint16_t tag, uint16_t type, uint32_t count, std::string value) {
    ifds_[ifd].push_back({tag, type, count, std::move(value), false});
  }
  // An entry whose 4-byte value field is `field` as written, whatever the count: a corrupt
  // offset, a huge count, a pointer to any IFD.
  void AddRaw(Ifd ifd, uint16_t tag, uint16_t type, uint32_t count, uint32_t field) {
    ifds_[ifd].push_back({tag, type, count, Word(field, 4), true});
  }
  void Ascii(Ifd ifd, uint16_t tag, const std::string& text) {
    Add(ifd, tag, kAscii, static_cast<uint32_t>(text.size() + 1), text + '\0');
  }
  void Short(Ifd ifd, uint16_t tag, uint16_t value) { Add(ifd, tag, kShort, 1, Word(value, 2)); }
  void Long(Ifd ifd, uint16_t tag, uint32_t value) { Add(ifd, tag, kLong, 1, Word(value, 4)); }
  void Byte(Ifd ifd, uint16_t tag, uint8_t value) { Add(ifd, tag, kByte, 1, std::string(1, char(value))); }
  void Rationals(Ifd ifd, uint16_t tag, std::initializer_list<std::pair<uint32_t, uint32_t>> values,
                 uint16_t type = kRational) {
    std::string bytes;
    for (const auto& [numerator, denominator] : values) bytes += Word(numerator, 4) + Word(denominator, 4);
    Add(ifd, tag, type, static_cast<uint32_t>(values.size()), bytes);
  }
  // IFD0's link to the next IFD (the thumbnail's): 0, none, unless a test points it elsewhere.
  void set_next_ifd(uint32_t offset) { next_ifd_ = offset; }

  std::string Build() const {
    std::vector<Field> ifds[3] = {ifds_[0], ifds_[1], ifds_[2]};
    // The pointers IFD0 holds (values filled in below, once the offsets are known).
    if (!ifds[kExif].empty()) ifds[kImage].push_back({0x8769, kLong, 1, Word(0, 4), true});
    if (!ifds[kGps].empty()) ifds[kImage].push_back({0x8825, kLong, 1, Word(0, 4), true});
    uint32_t offsets[3];
    uint32_t end = 8;
    for (int k = 0; k < 3; ++k) {
      offsets[k] = end;
      if (k == kImage || !ifds[k].empty()) end += static_cast<uint32_t>(2 + 12 * ifds[k].size() + 4);
    }
    std::string out = big_endian_ ? "MM" : "II";
    out += Word(42, 2) + Word(offsets[kImage], 4);
    std::string data;
    for (int k = 0; k < 3; ++k) {
      if (k != kImage && ifds[k].empty()) continue;
      out += Word(static_cast<uint32_t>(ifds[k].size()), 2);
      for (Field field : ifds[k]) {
        if (k == kImage && field.raw && (field.tag == 0x8769 || field.tag == 0x8825) && field.value == Word(0, 4)) {
          field.value = Word(offsets[field.tag == 0x8769 ? kExif : kGps], 4);
        }
        out += Word(field.tag, 2) + Word(field.type, 2) + Word(field.count, 4);
        if (field.raw || field.value.size() <= 4) {
          out += (field.value + std::string(4, '\0')).substr(0, 4);
        } else {
          out += Word(static_cast<uint32_t>(end + data.size()), 4);
          data += field.value;
        }
      }
      out += Word(k == kImage ? next_ifd_ : 0, 4);
    }
    return out + data;
  }

  std::string Word(uint32_t value, int size) const {
    std::string bytes(size, '\0');
    for (int k = 0; k < size; ++k) bytes[big_endian_ ? size - 1 - k : k] = static_cast<char>(value >> 8 * k);
    return bytes;
  }

 private:
  struct Field {
    uint16_t tag, type;
    uint32_t count;
    std::string value;
    bool raw;
  };
  bool big_endian_;
  std::vector<Field> ifds_[3];
  uint32_t next_ifd_ = 0;
};

std::string BigEndian16(size_t value) { return {static_cast<char>(value >> 8), static_cast<char>(value)}; }
std::string BigEndian32(uint32_t value) { return BigEndian16(value >> 16) + BigEndian16(value & 0xFFFF); }

std::string JpegSegment(uint8_t marker, const std::string& payload) {
  return std::string{'\xFF', static_cast<char>(marker)} + BigEndian16(payload.size() + 2) + payload;
}

// A JPEG's markers around its metadata: SOI, APP1 Exif, APP1 XMP, SOF0 (width x height), SOS
// and a few bytes of scan data (the reader stops at SOS), EOI.
std::string Jpeg(const std::string& tiff, const std::string& xmp = "", int width = 640, int height = 480) {
  std::string out = "\xFF\xD8";
  out += JpegSegment(0xE0, std::string("JFIF\0\1\1\0\0\1\0\1\0\0", 14));
  if (!tiff.empty()) out += JpegSegment(0xE1, std::string("Exif\0\0", 6) + tiff);
  if (!xmp.empty()) out += JpegSegment(0xE1, std::string("http://ns.adobe.com/xap/1.0/\0", 29) + xmp);
  out += JpegSegment(0xC0, std::string("\x08", 1) + BigEndian16(height) + BigEndian16(width) +
                               std::string("\x03\x01\x22\x00\x02\x11\x01\x03\x11\x01", 10));
  out += JpegSegment(0xDA, std::string("\x03\x01\x00\x02\x11\x03\x11\x00\x3F\x00", 10));
  return out + std::string("\x12\x34\x56\xFF\x00\x78\xFF\xD9", 8);
}

std::string PngChunk(const std::string& type, const std::string& data) {
  const std::string typed = type + data;
  return BigEndian32(static_cast<uint32_t>(data.size())) + typed + BigEndian32(Crc32(typed.data(), typed.size()));
}

// A PNG whose EXIF is an eXIf chunk and whose XMP is an uncompressed iTXt chunk.
std::string Png(const std::string& tiff, const std::string& xmp, uint32_t width, uint32_t height) {
  std::string out("\x89PNG\r\n\x1a\n", 8);
  out += PngChunk("IHDR", BigEndian32(width) + BigEndian32(height) + std::string("\x08\x02\x00\x00\x00", 5));
  out += PngChunk("eXIf", tiff);
  out += PngChunk("iTXt", std::string("XML:com.adobe.xmp\0\0\0\0\0", 22) + xmp);
  out += PngChunk("IDAT", std::string("\x78\x9c\x63\x00\x00\x00\x01\x00\x01", 9));
  return out + PngChunk("IEND", "");
}

std::string XmpPacket(const std::string& description) {
  return "<?xpacket begin='\xEF\xBB\xBF' id='W5M0MpCehiHzreSzNTczkc9d'?>\n"
         "<x:xmpmeta xmlns:x='adobe:ns:meta/'>\n"
         "<rdf:RDF xmlns:rdf='http://www.w3.org/1999/02/22-rdf-syntax-ns#'>\n" +
         description + "\n</rdf:RDF>\n</x:xmpmeta>\n" + std::string(200, ' ') + "\n<?xpacket end='w'?>";
}

fs::path WriteFile(const fs::path& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
  return path;
}

// The EXIF of a survey camera south of the equator and west of Greenwich, below sea level.
TiffBuilder SouthWestCamera(bool big_endian) {
  TiffBuilder tiff(big_endian);
  tiff.Ascii(kImage, 0x010F, "TestCam  ");  // Make, trailing spaces trimmed
  tiff.Ascii(kImage, 0x0110, "Model X");
  tiff.Ascii(kImage, 0x0132, "2021:01:01 00:00:00");  // DateTime: DateTimeOriginal wins
  tiff.Ascii(kExif, 0x9003, "2020:01:02 03:04:05");
  tiff.Rationals(kExif, 0x920A, {{88, 10}});          // FocalLength 8.8 mm
  tiff.Short(kExif, 0xA405, 24);                      // FocalLengthIn35mmFilm
  tiff.Long(kExif, 0xA002, 5472);                     // PixelXDimension
  tiff.Rationals(kExif, 0xA20E, {{54720, 132}});      // FocalPlaneXResolution, pixels per mm
  tiff.Short(kExif, 0xA210, 4);                       // FocalPlaneResolutionUnit: mm
  tiff.Ascii(kGps, 1, "S");
  tiff.Rationals(kGps, 2, {{33, 1}, {51, 1}, {306, 10}});
  tiff.Ascii(kGps, 3, "W");
  tiff.Rationals(kGps, 4, {{151, 1}, {12, 1}, {36, 1}});
  tiff.Byte(kGps, 5, 1);                              // GPSAltitudeRef: below sea level
  tiff.Rationals(kGps, 6, {{125, 10}});
  return tiff;
}

}  // namespace

TEST_CASE("EXIF in either byte order: GPS south, west and below sea level, focal lengths, sensor width") {
  const bool big_endian = GENERATE(true, false);
  const fs::path root = testing::FreshTempDir("metadata_exif");
  const ImageMetadata m =
      ReadImageMetadata(WriteFile(root / "south_west.jpg", Jpeg(SouthWestCamera(big_endian).Build(), "", 5472, 3648)));
  REQUIRE(m.width == 5472);
  REQUIRE(m.height == 3648);
  REQUIRE(m.make == "TestCam");
  REQUIRE(m.model == "Model X");
  REQUIRE(m.timestamp.value() == ParseDateTime("2020-01-02T03:04:05"));
  REQUIRE(m.gps->latitude == -(33 + 51 / 60.0 + 30.6 / 3600.0));
  REQUIRE(m.gps->longitude == -(151 + 12 / 60.0 + 36 / 3600.0));
  REQUIRE(m.gps->altitude == -12.5);
  REQUIRE(m.focal_mm.value() == 8.8);
  REQUIRE(m.focal_35mm.value() == 24);
  REQUIRE(m.sensor_width_mm.value() == Approx(13.2).epsilon(1e-12));
  REQUIRE(!m.attitude_deg.has_value());
}

TEST_CASE("XMP attitude as elements (senseFly) and as attributes (DJI), by namespace, not only prefix") {
  const fs::path root = testing::FreshTempDir("metadata_xmp");
  const std::string tiff = TiffBuilder(false).Build();  // an empty IFD0
  SECTION("elements") {
    const std::string xmp = XmpPacket(
        "<rdf:Description rdf:about='' xmlns:sensefly='http://ns.sensefly.com/sensefly/1.0/'>\n"
        "  <sensefly:Heading>30.438629150000001</sensefly:Heading>\n"
        "  <sensefly:PitchAngle> -1.403483152 </sensefly:PitchAngle>\n"
        "  <sensefly:RollAngle><![CDATA[-2.5]]></sensefly:RollAngle>\n"
        "</rdf:Description>");
    const ImageMetadata m = ReadImageMetadata(WriteFile(root / "elements.jpg", Jpeg(tiff, xmp)));
    REQUIRE(m.attitude_deg.value() == Eigen::Vector3d(-2.5, -1.403483152, 30.438629150000001));
    REQUIRE(m.width == 640);
    REQUIRE(!m.gps.has_value());
  }
  SECTION("attributes, one of them under another prefix bound to DJI's namespace") {
    const std::string xmp = XmpPacket(
        "<rdf:Description rdf:about='DJI Meta Data' xmlns:drone-dji=\"http://www.dji.com/drone-dji/1.0/\"\n"
        "   xmlns:dji='http://www.dji.com/drone-dji/1.0/' drone-dji:GimbalRollDegree=\"+0.00\"\n"
        "   dji:GimbalYawDegree='&#43;45.00' drone-dji:GimbalPitchDegree=\"-89.90\"/>");
    const ImageMetadata m = ReadImageMetadata(WriteFile(root / "attributes.jpg", Jpeg(tiff, xmp)));
    REQUIRE(m.attitude_deg.value() == Eigen::Vector3d(0, -89.9, 45));
  }
  SECTION("character references decoded where they stand, a long run of '&' kept as text") {
    const std::string xmp = XmpPacket(
        "<rdf:Description rdf:about='" + std::string(100000, '&') + "x;' "
        "xmlns:drone-dji='http://www.dji.com/drone-dji/1.0/' drone-dji:GimbalRollDegree='2&#x2e;25'\n"
        "   drone-dji:GimbalPitchDegree='&#x2D;1&#46;5' drone-dji:GimbalYawDegree='&#52;&#x35;'/>");
    // In a PNG's iTXt: a JPEG segment could not hold it.
    const ImageMetadata m = ReadImageMetadata(WriteFile(root / "references.png", Png(tiff, xmp, 640, 480)));
    REQUIRE(m.attitude_deg.value() == Eigen::Vector3d(2.25, -1.5, 45));
  }
  SECTION("DJI's gimbal wins over senseFly's IMU; a missing angle is 0") {
    const std::string xmp = XmpPacket(
        "<rdf:Description rdf:about='' xmlns:sensefly='http://ns.sensefly.com/sensefly/1.0/'>"
        "<sensefly:Heading>10</sensefly:Heading></rdf:Description>\n"
        "<rdf:Description rdf:about='' xmlns:drone-dji='http://www.dji.com/drone-dji/1.0/'>"
        "<drone-dji:GimbalYawDegree>20</drone-dji:GimbalYawDegree></rdf:Description>");
    const ImageMetadata m = ReadImageMetadata(WriteFile(root / "both.jpg", Jpeg(tiff, xmp)));
    REQUIRE(m.attitude_deg.value() == Eigen::Vector3d(0, 0, 20));
  }
  SECTION("not a number, a struct, or a packet that is not well-formed: no attitude") {
    const std::string description = GENERATE(
        std::string("<rdf:Description xmlns:sensefly='http://ns.sensefly.com/sensefly/1.0/' "
                    "sensefly:Heading='north'/>"),
        std::string("<rdf:Description xmlns:sensefly='http://ns.sensefly.com/sensefly/1.0/'><sensefly:Heading>"
                    "<rdf:Description><sensefly:Heading>5</sensefly:Heading></rdf:Description>"
                    "</sensefly:Heading></rdf:Description>"),
        std::string("<rdf:Description xmlns:sensefly='http://ns.sensefly.com/sensefly/1.0/'>"
                    "<sensefly:Heading>5</sensefly:Pitch></rdf:Description>"),
        std::string("<rdf:Description xmlns:sensefly='http://ns.sensefly.com/sensefly/1.0/' sensefly:Heading='5>"));
    const ImageMetadata m = ReadImageMetadata(WriteFile(root / "bad.jpg", Jpeg(tiff, XmpPacket(description))));
    REQUIRE(!m.attitude_deg.has_value());
    REQUIRE(m.height == 480);
  }
}

TEST_CASE("PNG: size from IHDR, EXIF from eXIf, XMP from iTXt, and TIFF: size from IFD0, XMP from tag 700") {
  const fs::path root = testing::FreshTempDir("metadata_png_tiff");
  const std::string xmp = XmpPacket(
      "<rdf:Description rdf:about='' xmlns:drone-dji='http://www.dji.com/drone-dji/1.0/' "
      "drone-dji:GimbalPitchDegree='-45.5'/>");
  SECTION("PNG") {
    const ImageMetadata m =
        ReadImageMetadata(WriteFile(root / "photo.png", Png(SouthWestCamera(true).Build(), xmp, 4000, 3000)));
    REQUIRE(m.width == 4000);
    REQUIRE(m.height == 3000);
    REQUIRE(m.make == "TestCam");
    REQUIRE(m.gps->altitude == -12.5);
    REQUIRE(m.attitude_deg.value() == Eigen::Vector3d(0, -45.5, 0));
  }
  SECTION("TIFF") {
    TiffBuilder tiff = SouthWestCamera(GENERATE(true, false));
    tiff.Long(kImage, 0x0100, 7000);  // ImageWidth
    tiff.Short(kImage, 0x0101, 5000);  // ImageLength
    tiff.Add(kImage, 700, kByte, static_cast<uint32_t>(xmp.size()), xmp);
    // The reader goes by the signature, not the extension.
    const ImageMetadata m = ReadImageMetadata(WriteFile(root / "photo.jpg", tiff.Build()));
    REQUIRE(m.width == 7000);
    REQUIRE(m.height == 5000);
    REQUIRE(m.model == "Model X");
    REQUIRE(m.gps->latitude < -33);
    REQUIRE(m.attitude_deg.value() == Eigen::Vector3d(0, -45.5, 0));
  }
}

TEST_CASE("damaged EXIF in a sound JPEG leaves its tags unset, a broken file structure is a clear error") {
  const fs::path root = testing::FreshTempDir("metadata_damaged");
  const auto read = [&](const std::string& jpeg) { return ReadImageMetadata(WriteFile(root / "damaged.jpg", jpeg)); };
  SECTION("a value past the end of the block: that tag alone is unset") {
    TiffBuilder tiff(true);
    tiff.AddRaw(kImage, 0x010F, kAscii, 20, 0xFFFFFF00);
    tiff.Ascii(kImage, 0x0110, "Model X");
    const ImageMetadata m = read(Jpeg(tiff.Build()));
    REQUIRE(m.make.empty());
    REQUIRE(m.model == "Model X");
  }
  SECTION("IFDs that point to themselves: each read once, no loop") {
    TiffBuilder tiff(false);
    tiff.Ascii(kImage, 0x010F, "Loop");
    tiff.AddRaw(kImage, 0x8769, kLong, 1, 8);  // the Exif IFD is IFD0 itself
    tiff.AddRaw(kImage, 0x8825, kLong, 1, 8);  // and so is the GPS IFD
    tiff.set_next_ifd(8);                      // and so is the next IFD
    const ImageMetadata m = read(Jpeg(tiff.Build()));
    REQUIRE(m.make == "Loop");
    REQUIRE(!m.gps.has_value());
    REQUIRE(!m.focal_mm.has_value());
  }
  SECTION("a count of 2^31 (16 GiB of rationals): the entry is dropped, nothing allocated for it") {
    TiffBuilder tiff(true);
    tiff.Ascii(kImage, 0x010F, "TestCam");
    tiff.AddRaw(kExif, 0x920A, kRational, 0x80000000u, 8);  // FocalLength
    tiff.Rationals(kExif, 0x920A, {{88, 10}});              // a sound one after it is found
    tiff.AddRaw(kGps, 2, kRational, 0x80000000u, 8);        // GPSLatitude
    tiff.Rationals(kGps, 4, {{151, 1}, {12, 1}, {36, 1}});
    const ImageMetadata m = read(Jpeg(tiff.Build()));
    REQUIRE(m.make == "TestCam");
    REQUIRE(m.focal_mm.value() == 8.8);
    REQUIRE(!m.gps.has_value());
  }
  SECTION("zero denominators and a huge resolution unit: unset, no undefined conversion") {
    TiffBuilder tiff(false);
    tiff.Rationals(kExif, 0x920A, {{88, 0}});
    tiff.Rationals(kExif, 0xA20E, {{1000, 1}});
    tiff.Rationals(kExif, 0xA210, {{0xFFFFFFFFu, 1}});
    tiff.Rationals(kGps, 2, {{33, 0}, {51, 1}, {30, 1}});
    tiff.Rationals(kGps, 4, {{151, 1}, {12, 1}, {36, 1}});
    const ImageMetadata m = read(Jpeg(tiff.Build()));
    REQUIRE(!m.focal_mm.has_value());
    REQUIRE(!m.sensor_width_mm.has_value());
    REQUIRE(!m.gps.has_value());  // no latitude degrees
  }
  SECTION("an IFD0 whose entry table runs past the block, or no TIFF header: no tags, the size kept") {
    std::string tiff = SouthWestCamera(true).Build();
    const auto [at, bytes] = GENERATE(std::pair<size_t, std::string>(8, "\xFF\xFF"),  // IFD0's entry count: 65535
                                      std::pair<size_t, std::string>(0, "XX"));         // the byte order mark
    tiff.replace(at, 2, bytes);
    const ImageMetadata m = read(Jpeg(tiff));
    REQUIRE(m.make.empty());
    REQUIRE(!m.gps.has_value());
    REQUIRE(!m.timestamp.has_value());
    REQUIRE(m.width == 640);
  }
  SECTION("every cut of a JPEG before its image data, and a segment length below 2: an error naming the file") {
    const std::string jpeg = Jpeg(SouthWestCamera(true).Build(), XmpPacket(""));
    const size_t scan = jpeg.find("\xFF\xDA");
    for (size_t size = 0; size <= scan; size += 7) {
      REQUIRE_THROWS_AS(read(jpeg.substr(0, size)), std::runtime_error);
    }
    REQUIRE_THROWS_WITH(read(jpeg.substr(0, 30)), Catch::Contains("damaged.jpg"));
    REQUIRE_THROWS_WITH(read(std::string("\xFF\xD8\xFF\xE1\x00\x01", 6) + jpeg.substr(2)), Catch::Contains("below 2"));
    // Cut inside the scan data the metadata is all there.
    REQUIRE(read(jpeg.substr(0, scan + 16)).make == "TestCam");
  }
  SECTION("every cut of the EXIF block inside a sound JPEG: read or unset, never out of bounds") {
    const std::string tiff = SouthWestCamera(false).Build();
    for (size_t size = 0; size <= tiff.size(); ++size) {
      const ImageMetadata m = read(Jpeg(tiff.substr(0, size)));
      REQUIRE(m.width == 640);
      if (size == tiff.size()) REQUIRE(m.gps.has_value());
    }
  }
  SECTION("a PNG cut inside a chunk is an error; garbage in its eXIf chunk leaves the EXIF unset") {
    const std::string png = Png(std::string(40, '\x7F'), XmpPacket(""), 32, 16);
    const ImageMetadata m = read(png);
    REQUIRE(m.width == 32);
    REQUIRE(m.make.empty());
    REQUIRE_THROWS_AS(read(png.substr(0, 60)), std::runtime_error);
  }
}
