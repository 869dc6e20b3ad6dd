// Checks of file headers before a parser library sees them, for the faults fuzzing found in those libraries.
// DICOM: a walk over the data elements that checks every declared length against the bytes that are
// there (GDCM allocates what a length claims, gigabytes for a corrupt one) and the element headers GDCM
// asserts on. MetaImage: the header fields ITK's MetaIO reads past or trusts for an allocation.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string_view>
#include <vector>

#include "mipcast/error.hpp"
#include "readers.hpp"

namespace mipcast {

namespace {

class Walker {
 public:
  Walker(const std::string& path, std::string_view bytes) : path_(path), b_(bytes) {}

  // The raw deflate stream of a deflated data set, from byte `pos` to its end marker (GDCM reads what a stream cut
  // short holds, and the series scan then leaves the file out without a word).
  void check_deflated(size_t pos) {
    z_stream z{};
    if (inflateInit2(&z, -15) != Z_OK) throw Error(path_ + ": cannot start the deflate decoder");
    std::vector<unsigned char> out(1 << 16);
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(b_.data() + pos));
    z.avail_in = uInt(b_.size() - pos);
    int code = Z_OK;
    while (code == Z_OK) {
      z.next_out = out.data();
      z.avail_out = uInt(out.size());
      code = inflate(&z, Z_NO_FLUSH);
      if (code == Z_BUF_ERROR && z.avail_in == 0) break;
      if (code == Z_BUF_ERROR) code = Z_OK;
    }
    const uint64_t got = z.total_out;
    const std::string msg = z.msg ? z.msg : "";
    inflateEnd(&z);
    if (code == Z_STREAM_END) return;
    if (code == Z_OK || code == Z_BUF_ERROR)
      throw Error(path_ + ": cut short: its deflated data set ends after " + std::to_string(got) +
                  " decompressed bytes, without its end marker");
    throw Error(path_ + ": corrupt deflated data set after " + std::to_string(got) + " decompressed bytes: " + msg);
  }

  // A Part 10 file: preamble, "DICM", file meta information, then the data set.
  DicomHeader run() {
    size_t pos = 132;
    header_.preamble = true;
    std::string& ts = header_.syntax;
    // File meta information: group 0002, explicit VR little endian.
    int prev = -1;
    while (pos + 8 <= b_.size() && u16(pos, true) == 0x0002) {
      const Element e = header(pos, true, true);
      if (int(e.elem) <= prev) fail(e, "is out of order in the file meta information");
      prev = e.elem;
      if (e.len == kUndefined) fail(e, "has an undefined length in the file meta information");
      need(e, e.len);
      if (e.elem == 0x0010) ts = trim(b_.substr(e.value, e.len));
      if (e.elem == 0x0000 && e.len == 4 && u32(e.value, true) > b_.size() - e.value - 4)
        fail(e, "(the group length) declares " + std::to_string(u32(e.value, true)) + " bytes, but only " +
                    std::to_string(b_.size() - e.value - 4) + " follow");
      pos = e.value + e.len;
    }
    if (ts == "1.2.840.10008.1.2.1.99") {  // deflated: the rest is a compressed stream, which must be whole
      check_deflated(pos);
      return header_;
    }
    const bool explicit_vr = ts != "1.2.840.10008.1.2", little = ts != "1.2.840.10008.1.2.2";
    // A syntax mipcast does not read: what matters is its series UID (read_dicom_dir), and a file whose walk
    // fails before it is refused in any series.
    if (!transfer_syntax_supported(ts)) {
      try {
        dataset(pos, b_.size(), explicit_vr, little, 0);
      } catch (const Error&) {
      }
      return header_;
    }
    dataset(pos, b_.size(), explicit_vr, little, 0);
    return header_;
  }

  // A bare data set (no preamble), as GDCM also accepts: explicit VR when the first element has one.
  DicomHeader run_bare() {
    const bool explicit_vr = b_[4] >= 'A' && b_[4] <= 'Z' && b_[5] >= 'A' && b_[5] <= 'Z';
    header_.syntax = explicit_vr ? "1.2.840.10008.1.2.1" : "1.2.840.10008.1.2";
    dataset(0, b_.size(), explicit_vr, true, 0);
    return header_;
  }

 private:
  static constexpr uint32_t kUndefined = 0xFFFFFFFFu;
  struct Element {
    uint16_t group, elem;
    char vr[2];
    uint32_t len;
    size_t at, value;
  };

  uint16_t u16(size_t p, bool little) const {
    const auto* q = reinterpret_cast<const unsigned char*>(b_.data() + p);
    return little ? uint16_t(q[0] | q[1] << 8) : uint16_t(q[0] << 8 | q[1]);
  }
  uint32_t u32(size_t p, bool little) const {
    return little ? uint32_t(u16(p, true)) | uint32_t(u16(p + 2, true)) << 16
                  : uint32_t(u16(p, false)) << 16 | uint32_t(u16(p + 2, false));
  }
  static std::string trim(std::string_view s) {
    while (!s.empty() && (s.back() == '\0' || s.back() == ' ')) s.remove_suffix(1);
    return std::string(s);
  }

  [[noreturn]] void fail(const Element& e, const std::string& what) const {
    std::ostringstream m;
    m << path_ << ": malformed DICOM: element (" << std::hex;
    m.width(4);
    m.fill('0');
    m << e.group << ",";
    m.width(4);
    m << e.elem << std::dec << ") at byte " << e.at << " " << what;
    throw Error(m.str());
  }
  void need(const Element& e, uint64_t n) const {
    if (n > b_.size() - e.value)
      fail(e, "declares " + std::to_string(n) + " bytes, but only " + std::to_string(b_.size() - e.value) + " follow");
  }

  Element header(size_t pos, bool explicit_vr, bool little) const {
    Element e{};
    e.at = pos;
    if (pos + 8 > b_.size()) {
      e.value = b_.size();
      fail(e, "is cut off");
    }
    e.group = u16(pos, little);
    e.elem = u16(pos + 2, little);
    if (e.group == 0xFFFE || !explicit_vr) {  // items and delimiters have no VR
      e.len = u32(pos + 4, little);
      e.value = pos + 8;
      return e;
    }
    e.vr[0] = b_[pos + 4];
    e.vr[1] = b_[pos + 5];
    static const std::string known =
        "AE AS AT CS DA DS DT FD FL IS LO LT OB OD OF OL OV OW PN SH SL SQ SS ST SV TM UC UI UL UN UR US UT UV";
    bool valid = false;
    for (size_t k = 0; k + 1 < known.size(); k += 3) valid |= known[k] == e.vr[0] && known[k + 1] == e.vr[1];
    if (!valid) {
      e.value = pos + 8;
      fail(e, "has an unknown value representation '" + std::string(e.vr, 2) + "'");
    }
    static const char* long_vrs[] = {"OB", "OD", "OF", "OL", "OV", "OW", "SQ", "SV", "UC", "UN", "UR", "UT", "UV"};
    bool long_form = false;
    for (const char* v : long_vrs) long_form |= std::memcmp(v, e.vr, 2) == 0;
    if (long_form) {
      if (pos + 12 > b_.size()) {
        e.value = b_.size();
        fail(e, "is cut off");
      }
      e.len = u32(pos + 8, little);
      e.value = pos + 12;
    } else {
      e.len = u16(pos + 6, little);
      e.value = pos + 8;
    }
    return e;
  }

  // Elements in [pos, end); returns where the walk stopped (after a sequence or item delimiter, or at end).
  size_t dataset(size_t pos, size_t end, bool explicit_vr, bool little, int depth) {
    if (depth > 64) throw Error(path_ + ": malformed DICOM: sequences nested more than 64 deep");
    while (pos + 8 <= end) {
      const Element e = header(pos, explicit_vr, little);
      if (e.group == 0xFFFE) {
        if (e.elem == 0xE00D || e.elem == 0xE0DD) return e.value;  // item or sequence delimiter
        if (e.elem != 0xE000) fail(e, "is not an item");
        if (e.len == kUndefined) {
          pos = dataset(e.value, end, explicit_vr, little, depth + 1);
        } else {
          need(e, e.len);
          dataset(e.value, e.value + e.len, explicit_vr, little, depth + 1);
          pos = e.value + e.len;
        }
        continue;
      }
      const bool sq = explicit_vr && std::memcmp(e.vr, "SQ", 2) == 0;
      if (e.len == kUndefined) {
        if (e.group == 0x7FE0 && e.elem == 0x0010) {  // encapsulated pixels
          if (depth == 0) header_.pixel_data = true;
          return fragments(e.value, little);
        }
        pos = dataset(e.value, end, explicit_vr, little, depth + 1);  // sequence (or UN) up to its delimiter
        continue;
      }
      need(e, e.len);
      if (e.group == 0x0028 && e.elem == 0x0002 && e.len == 2 && u16(e.value, little) > 4)
        fail(e, "(samples per pixel) is " + std::to_string(u16(e.value, little)) + ", more than 4");
      if (depth == 0) top_level_element(e, little);
      if (depth == 0 && e.group == 0x7FE0 && e.elem == 0x0010) check_pixel_length(e);
      if (sq) dataset(e.value, e.value + e.len, explicit_vr, little, depth + 1);
      pos = e.value + e.len;
    }
    return pos;
  }

  // What the readers take from the top-level data set: the series, the image's size and pixel format (also for the
  // pixel data check below), its plane and rescale, and where native pixel data are.
  void top_level_element(const Element& e, bool little) {
    DicomHeader& h = header_;
    const auto text = [&] { return trim(b_.substr(e.value, e.len)); };
    if (e.group == 0x0008 && e.elem == 0x0016) h.sop_class = text();
    if (e.group == 0x0020 && e.elem == 0x000E) h.series_uid = text();
    if (e.group == 0x0020 && e.elem == 0x0032) h.position = text();
    if (e.group == 0x0020 && e.elem == 0x0037) h.orientation = text();
    if (e.group >= 0x6000 && e.group <= 0x60FF && e.group % 2 == 0) h.other_image_elements = true;  // overlays
    if (e.group == 0x7FE0 && e.elem == 0x0010) {
      h.pixel_data = true;
      h.pixel_offset = e.value;
      h.pixel_bytes = e.len;
    }
    if (e.group != 0x0028) return;
    if (e.elem == 0x0004) h.photometric = text();
    if (e.elem == 0x0008) {
      h.frames = text();
      frames_ = uint64_t(std::max(1LL, std::strtoll(h.frames.c_str(), nullptr, 10)));  // LLONG_MAX if too large
    }
    if (e.elem == 0x0030) h.pixel_spacing = text();
    if (e.elem == 0x1052) h.intercept = text();
    if (e.elem == 0x1053) h.slope = text();
    if (e.elem == 0x2110) h.lossy = text();
    if (e.elem == 0x3000 || e.elem == 0x3010 || e.elem == 0x1040 || e.elem == 0x1041) h.other_image_elements = true;
    if (e.len != 2) return;
    const uint64_t v = u16(e.value, little);
    if (e.elem == 0x0010) rows_ = h.rows = v;
    if (e.elem == 0x0011) cols_ = h.cols = v;
    if (e.elem == 0x0100) bits_ = h.bits_allocated = v;
    if (e.elem == 0x0101) h.bits_stored = v;
    if (e.elem == 0x0102) h.high_bit = v;
    if (e.elem == 0x0103) h.pixel_representation = v;
    if (e.elem == 0x0002) samples_ = h.samples = v;
  }
  // Native pixel data must hold the pixels the header declares (GDCM reads a short one without a word).
  void check_pixel_length(const Element& e) const {
    if (!rows_ || !cols_ || !bits_) return;
    // Bits a frame needs (< 2^50: 16-bit rows, columns and bits allocated, at most 4 samples) against the bits there
    // are, without multiplying by the frame count, which a header can make anything up to 2^63.
    const uint64_t per_frame = rows_ * cols_ * std::max<uint64_t>(samples_, 1) * bits_;
    if (frames_ > uint64_t(e.len) * 8 / per_frame) {
      const bool fits = frames_ <= UINT64_MAX / per_frame;
      const uint64_t bits = per_frame * frames_;
      const std::string need = fits ? std::to_string(bits / 8 + (bits % 8 != 0)) : "more than 2^61";
      fail(e, "(pixel data) holds " + std::to_string(e.len) + " bytes, but " + std::to_string(rows_) + "x" +
                  std::to_string(cols_) + " pixels of " + std::to_string(bits_) + " bits" +
                  (frames_ > 1 ? " in " + std::to_string(frames_) + " frames" : "") + " need " + need);
    }
  }

  // Encapsulated pixel data: items of raw bytes up to a sequence delimiter.
  size_t fragments(size_t pos, bool little) {
    while (pos + 8 <= b_.size()) {
      const Element e = header(pos, false, little);
      if (e.group != 0xFFFE) fail(e, "is not a pixel data fragment");
      if (e.elem == 0xE0DD) return e.value;
      if (e.len == kUndefined) fail(e, "is a pixel data fragment of undefined length");
      need(e, e.len);
      pos = e.value + e.len;
    }
    return pos;
  }

  std::string path_;
  std::string_view b_;
  DicomHeader header_ = dicom_header();
  static DicomHeader dicom_header() {
    DicomHeader h;
    h.dicom = true;
    return h;
  }
  uint64_t rows_ = 0, cols_ = 0, bits_ = 0, samples_ = 1, frames_ = 1;
};

}  // namespace

DicomHeader check_dicom_file(const std::string& path) {
  // The whole file in one read (it is walked to its end), into a buffer each thread keeps for the next file, unless
  // it is large.
  thread_local std::unique_ptr<char[]> buffer;
  thread_local size_t capacity = 0;
  size_t size = 0;
  {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return {};  // unreadable files are reported by the reader
    struct stat st {};
    if (::fstat(fd, &st) == 0 && st.st_size > 0) {
      if (size_t(st.st_size) > capacity) {
        buffer.reset();
        buffer.reset(new char[size_t(st.st_size)]);
        capacity = size_t(st.st_size);
      }
      while (size < size_t(st.st_size)) {  // a file that grows meanwhile is read as it was
        const ssize_t n = ::read(fd, buffer.get() + size, size_t(st.st_size) - size);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        size += size_t(n);
      }
    }
    ::close(fd);
  }
  struct Release {  // a large buffer is not kept
    ~Release() {
      if (capacity > (size_t(16) << 20)) buffer.reset(), capacity = 0;
    }
  } release;
  const std::string_view bytes(buffer.get(), size);
  if (bytes.size() >= 132 && bytes.compare(128, 4, "DICM") == 0) return Walker(path, bytes).run();
  // Without a preamble GDCM still reads a data set that starts with a plausible group (0002 or 0008).
  if (bytes.size() >= 8 && bytes[1] == 0 && (bytes[0] == 2 || bytes[0] == 8)) return Walker(path, bytes).run_bare();
  return {};
}

void check_metaimage_header(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return;
  f.seekg(0, std::ios::end);
  const auto size = uint64_t(f.tellg());
  f.seekg(0);
  std::string line, compressed_size;
  // The header is "Key = Value" lines; ElementDataFile is the last one (its data may follow).
  for (int n = 0; n < 200 && std::getline(f, line); ++n) {
    const size_t eq = line.find('=');
    if (eq == std::string::npos) continue;
    auto trim = [](std::string s) {
      const size_t a = s.find_first_not_of(" \t\r"), b = s.find_last_not_of(" \t\r");
      return a == std::string::npos ? std::string() : s.substr(a, b - a + 1);
    };
    const std::string key = trim(line.substr(0, eq)), value = trim(line.substr(eq + 1));
    if (key == "CompressedDataSize") compressed_size = value;
    if (key == "NDims" || key == "DimSize") {  // MetaIO loops or allocates on a negative count
      std::istringstream in(value);
      long long v = 0;
      int n = 0;
      while (in >> v) {
        ++n;
        if (v < 1 || v > (key == "NDims" ? 16 : (1LL << 31)))
          throw Error(path + ": malformed MetaImage: " + key + " '" + value + "' is out of range");
      }
      if (n == 0 || !in.eof())
        throw Error(path + ": malformed MetaImage: " + key + " '" + value + "' is not a list of positive integers");
    }
    if (key == "ElementDataFile") {
      if (value.empty()) throw Error(path + ": malformed MetaImage: ElementDataFile has no value");
      if (compressed_size.empty()) return;
      // The compressed data are in this file after the header, or in the data file beside it.
      std::string file = path;
      uint64_t room = size;
      if (value != "LOCAL" && value != "LIST" && value.find_first_of("% ") == std::string::npos) {
        std::error_code ec;
        file = (std::filesystem::path(path).parent_path() / value).string();
        room = std::filesystem::file_size(file, ec);
        if (ec) return;  // MetaIO says the file is missing
      }
      char* end = nullptr;
      const double v = std::strtod(compressed_size.c_str(), &end);
      if (end == compressed_size.c_str() || *end || !(v >= 0) || v > double(room))
        throw Error(path + ": malformed MetaImage: CompressedDataSize '" + compressed_size + "' does not fit " +
                    (file == path ? "the file" : "its data file " + file) + " (" + std::to_string(room) + " bytes)");
      return;
    }
  }
}

}  // namespace mipcast
