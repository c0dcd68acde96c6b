#include "exif_reader.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstring>
#include <utility>

#include "g3ar/core/error.h"

namespace g3ar::internal {
namespace {

// TIFF field types (TIFF 6.0 section 2; 13 is EXIF's IFD pointer type).
enum TiffType : uint16_t {
  kByte = 1, kAscii = 2, kShort = 3, kLong = 4, kRational = 5, kSByte = 6, kUndefined = 7,
  kSShort = 8, kSLong = 9, kSRational = 10, kFloat = 11, kDouble = 12, kIfdPointer = 13,
};

// 0 for a type TIFF does not define: its entries are skipped, their size being unknown.
uint64_t TypeSize(uint16_t type) {
  switch (type) {
    case kByte: case kAscii: case kSByte: case kUndefined: return 1;
    case kShort: case kSShort: return 2;
    case kLong: case kSLong: case kFloat: case kIfdPointer: return 4;
    case kRational: case kSRational: case kDouble: return 8;
    default: return 0;
  }
}

bool IsByteType(uint16_t type) { return type == kByte || type == kAscii || type == kUndefined; }

constexpr uint16_t kExifIfdPointer = 0x8769, kGpsIfdPointer = 0x8825;

// The `size`-byte unsigned integer at `at` (which the caller has checked is inside `bytes`).
uint64_t Unsigned(const std::string& bytes, size_t at, int size, bool big_endian) {
  uint64_t value = 0;
  for (int k = 0; k < size; ++k) {
    const uint64_t byte = static_cast<uint8_t>(bytes[at + k]);
    value |= big_endian ? byte << 8 * (size - 1 - k) : byte << 8 * k;
  }
  return value;
}

uint32_t BigEndian(const std::string& bytes, size_t at, int size) {
  return static_cast<uint32_t>(Unsigned(bytes, at, size, true));
}

bool StartsWith(const std::string& bytes, std::string_view prefix) {
  return bytes.size() >= prefix.size() && std::string_view(bytes).substr(0, prefix.size()) == prefix;
}

// A width or height as ImageMetadata keeps it: 0 (not known) unless it fits an int.
int Pixels(std::optional<double> value) {
  return value && *value >= 0 && *value <= INT_MAX ? static_cast<int>(*value) : 0;
}

[[noreturn]] void ThrowUnreadable(const std::filesystem::path& path, const char* why) {
  G3AR_THROW_RUNTIME("cannot read the metadata of {}: {}", path.string(), why);
}

// ---- JPEG (ITU T.81 annex B; EXIF 2.32 section 4.5.4; XMP part 3, section 1.1.3) ----

constexpr int kSos = 0xDA, kEoi = 0xD9, kApp1 = 0xE1;
constexpr std::string_view kExifId("Exif\0\0", 6);
constexpr std::string_view kXmpId("http://ns.adobe.com/xap/1.0/\0", 29);

// SOF0..SOF15 but DHT (C4), JPG (C8) and DAC (CC), which share the range.
bool IsStartOfFrame(int marker) {
  return marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
}

// Markers without a length field: TEM, RSTn, SOI.
bool IsStandalone(int marker) { return marker == 0x01 || (marker >= 0xD0 && marker <= 0xD8); }

void ReadJpeg(std::ifstream& in, uint64_t size, const std::filesystem::path& path, ImageMetadataBlocks* blocks) {
  in.clear();
  in.seekg(2);
  uint64_t position = 2;
  bool exif_found = false, xmp_found = false;
  for (;;) {
    // As exiv2 did: bytes before a marker's 0xFF are skipped (some writers leave padding), and
    // so are the fill bytes 0xFF that may precede a marker code.
    int c = EOF;
    do {
      c = in.get();
      ++position;
    } while (c != EOF && c != 0xFF);
    while (c == 0xFF) {
      c = in.get();
      ++position;
    }
    if (c == EOF) ThrowUnreadable(path, "the JPEG ends before its image data");
    const int marker = c;
    if (marker == kSos || marker == kEoi) return;
    if (IsStandalone(marker)) continue;
    char length_bytes[2];
    if (!in.read(length_bytes, 2)) ThrowUnreadable(path, "the JPEG ends inside a marker");
    position += 2;
    const uint32_t length = static_cast<uint8_t>(length_bytes[0]) << 8 | static_cast<uint8_t>(length_bytes[1]);
    if (length < 2) ThrowUnreadable(path, "a JPEG segment's length is below 2");
    const uint64_t payload = length - 2;
    if (payload > size - std::min(size, position)) ThrowUnreadable(path, "the JPEG ends inside a segment");
    uint64_t consumed = 0;
    if (marker == kApp1 && (!exif_found || !xmp_found)) {
      std::string segment(payload, '\0');
      in.read(segment.data(), static_cast<std::streamsize>(payload));
      consumed = payload;
      if (!exif_found && StartsWith(segment, kExifId)) {
        // A block that is not TIFF or whose IFD0 is damaged gives no tags (exiv2: "Failed to
        // decode Exif metadata", the image read all the same).
        blocks->exif = TiffDirectories::Parse(ByteWindow(segment.substr(kExifId.size())));
        exif_found = true;
      } else if (!xmp_found && StartsWith(segment, kXmpId)) {
        blocks->xmp = segment.substr(kXmpId.size());
        xmp_found = true;
      }
    } else if (IsStartOfFrame(marker) && blocks->height == 0 && payload >= 5) {
      // Precision, then height and width. A height of 0 (given later by DNL) keeps looking.
      std::string frame(5, '\0');
      in.read(frame.data(), 5);
      consumed = 5;
      blocks->height = static_cast<int>(BigEndian(frame, 1, 2));
      blocks->width = static_cast<int>(BigEndian(frame, 3, 2));
    }
    if (!in) ThrowUnreadable(path, "the JPEG cannot be read");
    in.seekg(static_cast<std::streamoff>(payload - consumed), std::ios::cur);
    position += payload;
  }
}

// ---- PNG (PNG 3rd edition: IHDR, eXIf, iTXt) ----

constexpr std::string_view kPngSignature("\x89PNG\r\n\x1a\n", 8);
constexpr std::string_view kXmpKeyword("XML:com.adobe.xmp\0", 18);

// The text of an uncompressed iTXt chunk after its keyword: compression flag and method,
// language tag and translated keyword (each NUL-terminated), text. nullopt when compressed
// (that needs zlib, and Adobe's writers do not compress XMP) or cut short.
std::optional<std::string> InternationalText(const std::string& chunk, size_t after_keyword) {
  if (chunk.size() < after_keyword + 2 || chunk[after_keyword] != 0) return std::nullopt;
  size_t at = after_keyword + 2;
  for (int field = 0; field < 2; ++field) {
    const size_t end = chunk.find('\0', at);
    if (end == std::string::npos) return std::nullopt;
    at = end + 1;
  }
  return chunk.substr(at);
}

void ReadPng(const std::shared_ptr<std::ifstream>& file, uint64_t size, const std::filesystem::path& path,
             ImageMetadataBlocks* blocks) {
  const ByteWindow whole(file, 0, size);
  bool header_found = false, exif_found = false, xmp_found = false;
  // Each chunk takes at least 12 bytes, so the walk ends.
  for (uint64_t position = kPngSignature.size();;) {
    std::string head;
    if (!whole.Read(position, 8, &head)) ThrowUnreadable(path, "the PNG ends before its IEND chunk");
    const uint64_t length = BigEndian(head, 0, 4);
    const std::string type = head.substr(4, 4);
    const uint64_t data = position + 8;
    if (length > size - data) ThrowUnreadable(path, "the PNG ends inside a chunk");
    if (type == "IEND") return;
    std::string bytes;
    if (type == "IHDR" && !header_found && length >= 8 && whole.Read(data, 8, &bytes)) {
      const uint32_t width = BigEndian(bytes, 0, 4), height = BigEndian(bytes, 4, 4);
      blocks->width = width <= INT_MAX ? static_cast<int>(width) : 0;
      blocks->height = height <= INT_MAX ? static_cast<int>(height) : 0;
      header_found = true;
    } else if (type == "eXIf" && !exif_found) {
      blocks->exif = TiffDirectories::Parse(ByteWindow(file, data, length));
      exif_found = true;
    } else if (type == "iTXt" && !xmp_found && length <= kMaxXmpBytes + 1024 &&
               whole.Read(data, std::min<uint64_t>(length, kXmpKeyword.size()), &bytes) &&
               bytes == kXmpKeyword && whole.Read(data, length, &bytes)) {
      if (auto text = InternationalText(bytes, kXmpKeyword.size())) {
        blocks->xmp = std::move(*text);
        xmp_found = true;
      }
    }
    position = data + length + 4;  // and the CRC, not checked (exiv2 did not either)
  }
}

// ---- XMP (XMP part 1, section 7: the RDF serialization) ----

constexpr std::string_view kRdfNamespace = "http://www.w3.org/1999/02/22-rdf-syntax-ns#";
// Real packets nest a few levels: deeper ones are refused, so that a packet of '<a>'s does not
// make a stack of millions of elements.
constexpr size_t kMaxXmlDepth = 256;

bool IsXmlSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; }

struct QualifiedName {
  std::string_view prefix, local;
};
QualifiedName SplitName(std::string_view name) {
  const size_t colon = name.find(':');
  if (colon == std::string_view::npos) return {{}, name};
  return {name.substr(0, colon), name.substr(colon + 1)};
}

void AppendUtf8(uint32_t code, std::string* out) {
  if (code < 0x80) {
    out->push_back(static_cast<char>(code));
  } else if (code < 0x800) {
    out->push_back(static_cast<char>(0xC0 | code >> 6));
    out->push_back(static_cast<char>(0x80 | (code & 0x3F)));
  } else if (code < 0x10000) {
    out->push_back(static_cast<char>(0xE0 | code >> 12));
    out->push_back(static_cast<char>(0x80 | (code >> 6 & 0x3F)));
    out->push_back(static_cast<char>(0x80 | (code & 0x3F)));
  } else {
    out->push_back(static_cast<char>(0xF0 | code >> 18));
    out->push_back(static_cast<char>(0x80 | (code >> 12 & 0x3F)));
    out->push_back(static_cast<char>(0x80 | (code >> 6 & 0x3F)));
    out->push_back(static_cast<char>(0x80 | (code & 0x3F)));
  }
}

// XML's five named entities and character references; anything else is kept as written.
void AppendDecoded(std::string_view text, std::string* out) {
  for (size_t k = 0; k < text.size();) {
    // The longest reference is 12 characters after the '&': look no further (a long run of '&'
    // without ';' would otherwise make this quadratic).
    const size_t semicolon = text[k] == '&' ? text.substr(k, 14).find(';') : std::string_view::npos;  // from k
    if (semicolon == std::string_view::npos || semicolon > 12) {
      out->push_back(text[k++]);
      continue;
    }
    const std::string_view entity = text.substr(k + 1, semicolon - 1);
    static constexpr std::pair<std::string_view, char> kNamed[] = {
        {"lt", '<'}, {"gt", '>'}, {"amp", '&'}, {"quot", '"'}, {"apos", '\''}};
    bool decoded = false;
    for (const auto& [name, character] : kNamed) {
      if (entity == name) {
        out->push_back(character);
        decoded = true;
      }
    }
    if (!decoded && entity.size() >= 2 && entity[0] == '#') {
      const bool hex = entity[1] == 'x';
      const std::string_view digits = entity.substr(hex ? 2 : 1);
      uint32_t code = 0;
      bool valid = !digits.empty();
      for (const char d : digits) {
        const int value = d >= '0' && d <= '9'                ? d - '0'
                          : hex && d >= 'a' && d <= 'f'       ? d - 'a' + 10
                          : hex && d >= 'A' && d <= 'F'       ? d - 'A' + 10
                                                              : -1;
        if (value < 0 || code > 0x10FFFF) valid = false;
        if (!valid) break;
        code = code * (hex ? 16 : 10) + value;
      }
      if (valid && code > 0 && code <= 0x10FFFF) {
        AppendUtf8(code, out);
        decoded = true;
      }
    }
    if (decoded) {
      k += semicolon + 1;
    } else {
      out->push_back(text[k++]);
    }
  }
}

struct XmlAttribute {
  std::string_view name;
  std::string value;
};

// One start tag from `at` (on its '<') to past its '>': false when it is broken.
bool ParseStartTag(std::string_view xml, size_t* at, std::string_view* name,
                   std::vector<XmlAttribute>* attributes, bool* self_closing) {
  size_t k = *at + 1;
  const size_t name_begin = k;
  while (k < xml.size() && !IsXmlSpace(xml[k]) && xml[k] != '/' && xml[k] != '>') ++k;
  *name = xml.substr(name_begin, k - name_begin);
  if (name->empty()) return false;
  attributes->clear();
  for (;;) {
    while (k < xml.size() && IsXmlSpace(xml[k])) ++k;
    if (k >= xml.size()) return false;
    if (xml[k] == '>' || xml.substr(k, 2) == "/>") {
      *self_closing = xml[k] == '/';
      *at = k + (*self_closing ? 2 : 1);
      return true;
    }
    const size_t attribute_begin = k;
    while (k < xml.size() && !IsXmlSpace(xml[k]) && xml[k] != '=' && xml[k] != '>' && xml[k] != '/') ++k;
    XmlAttribute attribute{xml.substr(attribute_begin, k - attribute_begin), {}};
    while (k < xml.size() && IsXmlSpace(xml[k])) ++k;
    if (attribute.name.empty() || k >= xml.size() || xml[k] != '=') return false;
    ++k;
    while (k < xml.size() && IsXmlSpace(xml[k])) ++k;
    if (k >= xml.size() || (xml[k] != '"' && xml[k] != '\'')) return false;
    const size_t close = xml.find(xml[k], k + 1);
    if (close == std::string_view::npos) return false;
    AppendDecoded(xml.substr(k + 1, close - k - 1), &attribute.value);
    attributes->push_back(std::move(attribute));
    k = close + 1;
  }
}

}  // namespace

// ---- ByteWindow ----

ByteWindow::ByteWindow(std::string bytes)
    : memory_(std::make_shared<const std::string>(std::move(bytes))), size_(memory_->size()) {}

ByteWindow::ByteWindow(std::shared_ptr<std::ifstream> file, uint64_t begin, uint64_t size)
    : file_(std::move(file)), begin_(begin), size_(size) {}

bool ByteWindow::Read(uint64_t offset, uint64_t count, std::string* out) const {
  if (offset > size_ || count > size_ - offset) return false;
  if (count == 0) {  // all a default window (no memory, no file, size 0) can give
    out->clear();
    return true;
  }
  if (memory_ != nullptr) {
    out->assign(*memory_, static_cast<size_t>(begin_ + offset), static_cast<size_t>(count));
    return true;
  }
  std::string bytes(static_cast<size_t>(count), '\0');
  file_->clear();
  file_->seekg(static_cast<std::streamoff>(begin_ + offset));
  file_->read(bytes.data(), static_cast<std::streamsize>(count));
  if (!*file_) return false;
  *out = std::move(bytes);
  return true;
}

// ---- TiffDirectories ----

TiffDirectories TiffDirectories::Parse(ByteWindow bytes) {
  TiffDirectories directories;
  std::string header;
  if (!bytes.Read(0, 8, &header)) return {};
  if (StartsWith(header, "MM")) {
    directories.big_endian_ = true;
  } else if (!StartsWith(header, "II")) {
    return {};
  }
  directories.bytes_ = std::move(bytes);
  if (Unsigned(header, 2, 2, directories.big_endian_) != 42) return {};
  if (!directories.ReadDirectory(Unsigned(header, 4, 4, directories.big_endian_), &directories.image_)) return {};
  for (const auto& [pointer, entries] : {std::pair(kExifIfdPointer, &directories.exif_),
                                         std::pair(kGpsIfdPointer, &directories.gps_)}) {
    const Entry* entry = directories.Find(TiffIfd::kImage, pointer);
    if (entry == nullptr || entry->count == 0 ||
        (entry->type != kLong && entry->type != kSLong && entry->type != kIfdPointer)) {
      continue;
    }
    std::string offset;
    if (directories.bytes_.Read(entry->value_offset, 4, &offset)) {
      directories.ReadDirectory(Unsigned(offset, 0, 4, directories.big_endian_), entries);
    }
  }
  return directories;
}

bool TiffDirectories::ReadDirectory(uint64_t offset, std::vector<Entry>* entries) const {
  std::string count_bytes, table;
  if (!bytes_.Read(offset, 2, &count_bytes)) return false;
  const uint64_t count = Unsigned(count_bytes, 0, 2, big_endian_);
  if (!bytes_.Read(offset + 2, count * 12, &table)) return false;
  entries->reserve(count);
  for (size_t at = 0; at < table.size(); at += 12) {
    Entry entry;
    entry.tag = static_cast<uint16_t>(Unsigned(table, at, 2, big_endian_));
    entry.type = static_cast<uint16_t>(Unsigned(table, at + 2, 2, big_endian_));
    entry.count = static_cast<uint32_t>(Unsigned(table, at + 4, 4, big_endian_));
    const uint64_t type_size = TypeSize(entry.type);
    if (type_size == 0) continue;
    const uint64_t size = type_size * entry.count;  // at most 8 x (2^32 - 1): no overflow
    // Up to 4 bytes sit in the entry itself, more at the offset it gives.
    entry.value_offset = size <= 4 ? offset + 2 + at + 8 : Unsigned(table, at + 8, 4, big_endian_);
    if (entry.value_offset > bytes_.size() || size > bytes_.size() - entry.value_offset) continue;
    entries->push_back(entry);
  }
  return true;
}

const TiffDirectories::Entry* TiffDirectories::Find(TiffIfd ifd, uint16_t tag) const {
  const std::vector<Entry>& entries = ifd == TiffIfd::kImage ? image_ : ifd == TiffIfd::kExif ? exif_ : gps_;
  const auto it = std::find_if(entries.begin(), entries.end(), [&](const Entry& e) { return e.tag == tag; });
  return it == entries.end() ? nullptr : &*it;
}

std::optional<double> TiffDirectories::Number(TiffIfd ifd, uint16_t tag, uint32_t index) const {
  const Entry* entry = Find(ifd, tag);
  if (entry == nullptr || index >= entry->count) return std::nullopt;
  const uint64_t size = TypeSize(entry->type);
  std::string raw;
  if (!bytes_.Read(entry->value_offset + index * size, size, &raw)) return std::nullopt;
  const uint64_t bits = Unsigned(raw, 0, static_cast<int>(std::min<uint64_t>(size, 4)), big_endian_);
  double numerator = 0, denominator = 1;
  switch (entry->type) {
    case kSByte: numerator = static_cast<int8_t>(bits); break;
    case kSShort: numerator = static_cast<int16_t>(bits); break;
    case kSLong: numerator = static_cast<int32_t>(bits); break;
    case kRational:
      numerator = static_cast<double>(bits);
      denominator = static_cast<double>(Unsigned(raw, 4, 4, big_endian_));
      break;
    case kSRational:
      numerator = static_cast<int32_t>(bits);
      denominator = static_cast<int32_t>(Unsigned(raw, 4, 4, big_endian_));
      break;
    case kFloat: {
      const uint32_t word = static_cast<uint32_t>(bits);
      float value;
      std::memcpy(&value, &word, 4);
      numerator = value;
      break;
    }
    case kDouble: {
      const uint64_t word = Unsigned(raw, 0, 8, big_endian_);
      double value;
      std::memcpy(&value, &word, 8);
      numerator = value;
      break;
    }
    default: numerator = static_cast<double>(bits); break;  // BYTE, ASCII, UNDEFINED, SHORT, LONG, IFD
  }
  if (denominator == 0) return std::nullopt;
  const double value = numerator / denominator;
  return std::isfinite(value) ? std::optional<double>(value) : std::nullopt;
}

std::optional<std::string> TiffDirectories::Text(TiffIfd ifd, uint16_t tag) const {
  const Entry* entry = Find(ifd, tag);
  if (entry == nullptr || !IsByteType(entry->type)) return std::nullopt;
  std::string text;
  if (!bytes_.Read(entry->value_offset, std::min<uint64_t>(entry->count, kMaxTextBytes), &text)) return std::nullopt;
  text.resize(std::min(text.size(), text.find('\0')));
  return text;
}

std::optional<std::string> TiffDirectories::Bytes(TiffIfd ifd, uint16_t tag, uint64_t max_size) const {
  const Entry* entry = Find(ifd, tag);
  if (entry == nullptr || !IsByteType(entry->type) || entry->count > max_size) return std::nullopt;
  std::string bytes;
  if (!bytes_.Read(entry->value_offset, entry->count, &bytes)) return std::nullopt;
  return bytes;
}

// ---- XmpProperties ----

XmpProperties::XmpProperties(std::string_view xml) {
  enum class Role { kOther, kRdf, kDescription, kProperty };
  struct Element {
    std::string_view name;
    size_t namespaces_before = 0;
    Role role = Role::kOther;
    bool simple = true;  // a property with no child element and no attribute but xml:lang
    Property property;
  };
  std::vector<Element> open;
  std::vector<std::pair<std::string_view, std::string>> namespaces;  // prefix, URI; innermost last
  std::vector<XmlAttribute> attributes;
  std::vector<Property> found;
  const auto resolve = [&](std::string_view prefix) -> std::string {
    for (auto it = namespaces.rbegin(); it != namespaces.rend(); ++it) {
      if (it->first == prefix) return it->second;
    }
    return {};
  };
  const auto is_rdf = [&](std::string_view name, std::string_view local) {
    const QualifiedName q = SplitName(name);
    if (q.local != local) return false;
    const std::string uri = resolve(q.prefix);
    return uri == kRdfNamespace || (uri.empty() && q.prefix == "rdf");
  };
  const auto close = [&] {
    Element& element = open.back();
    if (element.role == Role::kProperty && element.simple) found.push_back(std::move(element.property));
    namespaces.resize(element.namespaces_before);
    open.pop_back();
  };
  for (size_t at = 0; at < xml.size();) {
    const size_t tag = std::min(xml.find('<', at), xml.size());
    if (!open.empty() && open.back().role == Role::kProperty) {
      AppendDecoded(xml.substr(at, tag - at), &open.back().property.value);
    }
    if (tag == xml.size()) break;
    const std::string_view rest = xml.substr(tag);
    const auto skip_past = [&](std::string_view end, size_t from) {
      const size_t found_at = xml.find(end, tag + from);
      return found_at == std::string_view::npos ? std::string_view::npos : found_at + end.size();
    };
    size_t next = std::string_view::npos;
    if (rest.substr(0, 2) == "<?") {
      next = skip_past("?>", 2);
    } else if (rest.substr(0, 4) == "<!--") {
      next = skip_past("-->", 4);
    } else if (rest.substr(0, 9) == "<![CDATA[") {
      next = skip_past("]]>", 9);
      if (next != std::string_view::npos && !open.empty() && open.back().role == Role::kProperty) {
        open.back().property.value.append(xml.substr(tag + 9, next - 3 - (tag + 9)));
      }
    } else if (rest.substr(0, 2) == "<!") {
      next = skip_past(">", 2);
    } else if (rest.substr(0, 2) == "</") {
      next = skip_past(">", 2);
      if (next != std::string_view::npos) {
        std::string_view name = xml.substr(tag + 2, next - 1 - (tag + 2));
        while (!name.empty() && IsXmlSpace(name.back())) name.remove_suffix(1);
        if (open.empty() || open.back().name != name) return;
        close();
      }
    } else {
      next = tag;
      std::string_view name;
      bool self_closing = false;
      if (!ParseStartTag(xml, &next, &name, &attributes, &self_closing) || open.size() >= kMaxXmlDepth) return;
      const Role parent = open.empty() ? Role::kOther : open.back().role;
      if (!open.empty()) open.back().simple = false;
      Element element;
      element.name = name;
      element.namespaces_before = namespaces.size();
      for (const XmlAttribute& attribute : attributes) {
        if (attribute.name == "xmlns") namespaces.emplace_back(std::string_view(), attribute.value);
        if (attribute.name.substr(0, 6) == "xmlns:") namespaces.emplace_back(attribute.name.substr(6), attribute.value);
      }
      if (is_rdf(name, "RDF")) {
        element.role = Role::kRdf;
      } else if (parent == Role::kRdf && is_rdf(name, "Description")) {
        element.role = Role::kDescription;
        for (const XmlAttribute& attribute : attributes) {
          const QualifiedName q = SplitName(attribute.name);
          // Namespace declarations, rdf:about and the like, xml:lang: not properties.
          if (q.prefix.empty() || q.prefix == "xmlns" || q.prefix == "xml" || is_rdf(attribute.name, q.local)) continue;
          found.push_back({resolve(q.prefix), std::string(q.prefix), std::string(q.local), attribute.value});
        }
      } else if (parent == Role::kDescription) {
        element.role = Role::kProperty;
        const QualifiedName q = SplitName(name);
        element.property = {resolve(q.prefix), std::string(q.prefix), std::string(q.local), {}};
        for (const XmlAttribute& attribute : attributes) {
          const QualifiedName a = SplitName(attribute.name);
          // rdf:parseType, rdf:resource and qualifiers make a struct, a URI or a qualified value.
          if (attribute.name != "xml:lang" && a.prefix != "xmlns" && attribute.name != "xmlns") element.simple = false;
        }
      }
      open.push_back(std::move(element));
      if (self_closing) close();
    }
    if (next == std::string_view::npos) return;
    at = next;
  }
  if (open.empty()) properties_ = std::move(found);
}

std::optional<std::string> XmpProperties::Find(std::string_view namespace_uri, std::string_view prefix,
                                               std::string_view name) const {
  for (const Property& property : properties_) {
    if (property.name == name && (property.namespace_uri == namespace_uri || property.prefix == prefix)) {
      return property.value;
    }
  }
  return std::nullopt;
}

// ---- ReadImageMetadataBlocks ----

ImageMetadataBlocks ReadImageMetadataBlocks(const std::filesystem::path& path) {
  auto file = std::make_shared<std::ifstream>(path, std::ios::binary);
  if (!*file) G3AR_THROW_RUNTIME("cannot open {}", path.string());
  file->seekg(0, std::ios::end);
  const std::streamoff end = file->tellg();
  if (end < 0) ThrowUnreadable(path, "its size is not known");
  const uint64_t size = static_cast<uint64_t>(end);
  std::string signature;
  ByteWindow(file, 0, size).Read(0, std::min<uint64_t>(size, 8), &signature);
  ImageMetadataBlocks blocks;
  if (StartsWith(signature, "\xFF\xD8")) {
    ReadJpeg(*file, size, path, &blocks);
  } else if (StartsWith(signature, std::string_view("II*\0", 4)) ||
             StartsWith(signature, std::string_view("MM\0*", 4))) {
    blocks.exif = TiffDirectories::Parse(ByteWindow(file, 0, size));
    blocks.width = Pixels(blocks.exif.Number(TiffIfd::kImage, 0x0100));   // ImageWidth
    blocks.height = Pixels(blocks.exif.Number(TiffIfd::kImage, 0x0101));  // ImageLength
    blocks.xmp = blocks.exif.Bytes(TiffIfd::kImage, 700, kMaxXmpBytes).value_or("");
  } else if (signature == kPngSignature) {
    ReadPng(file, size, path, &blocks);
  } else {
    ThrowUnreadable(path, "not a JPEG, TIFF or PNG file");
  }
  return blocks;
}

}  // namespace g3ar::internal
