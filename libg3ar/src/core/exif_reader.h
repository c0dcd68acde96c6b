// The metadata blocks of a photo, read by libg3ar itself: exiv2 (GPL-2.0+) would put every
// program that links libg3ar under the GPL. Only what core/image_metadata.cc needs: the stored
// image's size, the EXIF directories (IFD0, Exif IFD, GPS IFD) of JPEG APP1, PNG eXIf or a TIFF
// file, and the XMP packet. Every offset and count of the file is checked against the block it
// points into, so damaged or hostile bytes read nothing outside it, follow no cycle and allocate
// no more than the block holds (or a fixed cap).
//
// ImageMetadata gets exiv2 0.27's values from it on every photo of ../shared/data and on 5,500
// other JPEG, TIFF and PNG files of a Debian machine but five PNGs (below). Where it differs, on
// purpose: LONG and RATIONAL parts at or above 2^31 are unsigned (exiv2 made them negative),
// SBYTE is signed; FLOAT and DOUBLE are taken as they are (exiv2 went through a rational
// approximation of a float); text tags stored as BYTE or UNDEFINED are text (exiv2 printed
// their byte values); an XMP property is found by its namespace URI as well as by its prefix,
// and the XMP is not checked as fully as exiv2's XMP SDK did; compressed PNG text (ImageMagick's
// "Raw profile type exif", compressed iTXt XMP), which needs zlib (the five PNGs), and formats
// other than JPEG, TIFF and PNG are not read.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace g3ar::internal {

// Bounded random access to a block of bytes: a segment read into memory (a JPEG's APP1) or a
// window of an open file (a whole TIFF file, a PNG chunk), which is not read whole for its tags.
// Reading a file window moves its stream: one thread at a time.
class ByteWindow {
 public:
  ByteWindow() = default;
  explicit ByteWindow(std::string bytes);
  ByteWindow(std::shared_ptr<std::ifstream> file, uint64_t begin, uint64_t size);

  uint64_t size() const { return size_; }
  // `count` bytes from `offset` into `out`; false, and `out` untouched, unless all are inside.
  bool Read(uint64_t offset, uint64_t count, std::string* out) const;

 private:
  std::shared_ptr<const std::string> memory_;
  std::shared_ptr<std::ifstream> file_;
  uint64_t begin_ = 0, size_ = 0;
};

// The directories a tag number is looked up in (exiv2's groups Exif.Image, Exif.Photo,
// Exif.GPSInfo): the same number means different things in each.
enum class TiffIfd { kImage, kExif, kGps };

// The EXIF directories of a TIFF structure (TIFF 6.0 section 2, EXIF 2.32 section 4.6): IFD0
// and the Exif and GPS IFDs that IFD0 points to. Other IFDs (the thumbnail's IFD1, maker
// notes, interoperability) are not read, so no chain of pointers is followed and an IFD that
// points to itself or to another is read once as the directory its pointer names.
class TiffDirectories {
 public:
  // No tags (empty()) when `bytes` do not start with a TIFF header or IFD0 cannot be read. A
  // directory whose entry table runs past the block is skipped whole (as exiv2 did), an entry
  // whose value does, or whose type is unknown, alone.
  static TiffDirectories Parse(ByteWindow bytes);

  bool empty() const { return image_.empty() && exif_.empty() && gps_.empty(); }
  // Component `index` of the first `tag` of `ifd` as a number: integer types as they are,
  // (S)RATIONAL as numerator / denominator, BYTE, UNDEFINED and ASCII as their byte values (as
  // exiv2's toRational did). nullopt when absent, `index` is past its count, the denominator is
  // 0 or the value is not finite.
  std::optional<double> Number(TiffIfd ifd, uint16_t tag, uint32_t index = 0) const;
  // An ASCII, BYTE or UNDEFINED value up to its first NUL (at most kMaxTextBytes of it).
  std::optional<std::string> Text(TiffIfd ifd, uint16_t tag) const;
  // The bytes of a BYTE, UNDEFINED or ASCII value (TIFF tag 700, XMP); nullopt when longer
  // than `max_size`.
  std::optional<std::string> Bytes(TiffIfd ifd, uint16_t tag, uint64_t max_size) const;

  static constexpr uint64_t kMaxTextBytes = 64 * 1024;

 private:
  struct Entry {
    uint16_t tag = 0, type = 0;
    uint32_t count = 0;
    uint64_t value_offset = 0;  // in bytes_; count x the type's size bytes there are inside
  };
  bool ReadDirectory(uint64_t offset, std::vector<Entry>* entries) const;
  const Entry* Find(TiffIfd ifd, uint16_t tag) const;

  ByteWindow bytes_;
  bool big_endian_ = false;
  std::vector<Entry> image_, exif_, gps_;
};

// The simple properties of an XMP packet: the attributes (drone-dji:GimbalPitchDegree="-89.90")
// and the text-only child elements (<sensefly:Heading>30.4</sensefly:Heading>) of the
// rdf:Description elements of rdf:RDF, with XML's entities decoded. A packet that is not
// well-formed as far as this reader checks (unbalanced tags, broken attributes) has none, as
// exiv2's XMP SDK gave none.
class XmpProperties {
 public:
  XmpProperties() = default;
  explicit XmpProperties(std::string_view packet);

  bool empty() const { return properties_.empty(); }
  // The first property `name` whose prefix is bound to `namespace_uri`, or whose prefix is
  // `prefix` (exiv2 matched the key text, whatever the prefix was bound to).
  std::optional<std::string> Find(std::string_view namespace_uri, std::string_view prefix,
                                  std::string_view name) const;

 private:
  struct Property {
    std::string namespace_uri, prefix, name, value;
  };
  std::vector<Property> properties_;
};

// What an image file holds for core/image_metadata.cc.
struct ImageMetadataBlocks {
  int width = 0, height = 0;  // 0: not known
  TiffDirectories exif;
  std::string xmp;  // the packet, empty when none
};

// The largest XMP packet kept (a DJI or senseFly packet is under 10 KB): a larger one is ignored.
constexpr uint64_t kMaxXmpBytes = 16 * 1024 * 1024;

// Reads a JPEG (markers from SOI to SOS: the first APP1 "Exif", the first APP1 XMP, the first
// SOFn with a height), a TIFF (IFD0's ImageWidth and ImageLength, XMP in tag 700) or a PNG
// (IHDR, eXIf, iTXt "XML:com.adobe.xmp" uncompressed), told apart by their signatures, not by
// the file's extension. Throws std::runtime_error naming `path` when the file cannot be read,
// is none of these, or its JPEG markers or PNG chunks end before the image data. Damaged EXIF
// or XMP inside a sound file leaves the tags it holds unread, not the image.
ImageMetadataBlocks ReadImageMetadataBlocks(const std::filesystem::path& path);

}  // namespace g3ar::internal
