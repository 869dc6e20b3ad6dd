// Image outputs, each written atomically: a temporary file in the target directory, renamed on success.
#include <fcntl.h>
#include <png.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <sstream>

#include "mipcast/atomic_file.hpp"
#include "mipcast/encode.hpp"
#include "mipcast/error.hpp"

namespace fs = std::filesystem;

namespace mipcast {

namespace {

// Temporary files being written, for the signal handler to remove (a process killed with SIGKILL cannot).
constexpr int kSlots = 16;
std::atomic<const char*> in_flight[kSlots];
std::atomic<bool> dying{false};  // set by the handler before it removes the files

void remove_in_flight_and_reraise(int sig) {
  dying = true;
  // Twice: a writer on another thread (the encoding worker) may be creating its file right now. It registers
  // the name before creating the file and removes the file itself when it sees `dying` afterwards, but the
  // process may end before it gets there; the second pass, a little later, removes what it created meanwhile.
  for (int pass = 0; pass < 2; ++pass) {
    for (auto& slot : in_flight)
      if (const char* p = slot.load()) ::unlink(p);
    if (pass == 0) {
      const timespec pause_for{0, 20 * 1000 * 1000};
      nanosleep(&pause_for, nullptr);
    }
  }
  std::signal(sig, SIG_DFL);
  std::raise(sig);
}

/// Registers `name` with the signal handler; the slot taken, or -1 when all are taken (the file is then removed only
/// by its owner).
int claim_slot(const char* name) {
  for (int i = 0; i < kSlots; ++i) {
    const char* expected = nullptr;
    if (in_flight[i].compare_exchange_strong(expected, name)) return i;
  }
  return -1;
}

}  // namespace

void install_output_cleanup() {
  for (int sig : {SIGINT, SIGTERM, SIGHUP, SIGQUIT}) std::signal(sig, remove_in_flight_and_reraise);
  std::signal(SIGXFSZ, SIG_IGN);  // past a file size limit, write() fails with EFBIG and is reported
}

ScratchFile::ScratchFile(const std::string& path) : path_(path), name_(path.begin(), path.end()) {
  name_.push_back('\0');
  slot_ = claim_slot(name_.data());
}

ScratchFile::~ScratchFile() {
  ::unlink(name_.data());
  if (slot_ >= 0) in_flight[slot_] = nullptr;
}

AtomicFile::AtomicFile(const std::string& path) : path_(path) {
  const fs::path target(path);
  fs::path dir = target.parent_path();
  if (dir.empty()) dir = ".";
  std::string tmpl = dir.string();
  tmpl += "/.";
  tmpl += target.filename().string();
  tmpl += ".tmp.XXXXXX";
  tmp_.assign(tmpl.begin(), tmpl.end());
  tmp_.push_back('\0');
  // Registered before the file exists: a signal between its creation and the registration would leave it.
  slot_ = claim_slot(tmp_.data());
  fd_ = mkstemp(tmp_.data());
  if (fd_ < 0) {
    const int err = errno;
    if (slot_ >= 0) in_flight[slot_] = nullptr;
    throw Error(path + ": cannot create output file: " + std::strerror(err));
  }
  if (dying) {  // the handler may have run on another thread before the file existed
    ::unlink(tmp_.data());
    for (;;) pause();
  }
}

AtomicFile::~AtomicFile() {
  if (!committed_) {
    if (fd_ >= 0) ::close(fd_);
    ::unlink(tmp_.data());
  }
  if (slot_ >= 0) in_flight[slot_] = nullptr;
}

void AtomicFile::write(const void* data, size_t n) {
  const char* p = static_cast<const char*>(data);
  size_t done = 0;
  while (done < n) {
    const ssize_t w = ::write(fd_, p + done, n - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      throw Error(path_ + ": write failed: " + std::strerror(errno));
    }
    done += size_t(w);
  }
}

void AtomicFile::commit() {
  fchmod(fd_, 0644);
  if (::fsync(fd_) != 0 && errno != EINVAL) throw Error(path_ + ": write failed: " + std::strerror(errno));
  const int rc = ::close(fd_);
  fd_ = -1;
  if (rc != 0 || std::rename(tmp_.data(), path_.c_str()) != 0)
    throw Error(path_ + ": cannot write output file: " + std::strerror(errno));
  committed_ = true;
}

void write_file_atomic(const std::string& path, const std::string& bytes) {
  AtomicFile f(path);
  f.write(bytes.data(), bytes.size());
  f.commit();
}

namespace {
void png_append(png_structp png, png_bytep data, png_size_t n) {
  auto* s = static_cast<std::string*>(png_get_io_ptr(png));
  s->append(reinterpret_cast<const char*>(data), n);
}
void png_flush_noop(png_structp) {}
}  // namespace

namespace {
std::string encode_png_channels(int width, int height, std::span<const uint8_t> gray, int level, int channels) {
  if (width < 1 || height < 1 || width > 65535 || height > 65535)
    throw Error("png", "width and height must be in 1..65535");
  const size_t row = size_t(width) * size_t(channels);
  if (gray.size() < row * size_t(height))
    throw Error("png", "holds " + std::to_string(gray.size()) + " values, " + std::to_string(width) + "x" +
                           std::to_string(height) + " needs " + std::to_string(row * size_t(height)));
  std::string bytes;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_write_struct(&png, &info);
    throw Error("png: cannot initialise the encoder");
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw Error("png: encoding failed");
  }
  png_set_write_fn(png, &bytes, png_append, png_flush_noop);
  png_set_compression_level(png, std::clamp(level, 1, 9));
  // One filter (Paeth) and zlib's run-length strategy instead of libpng's per-row filter search with full
  // deflate: several times faster on projection images, and no larger (docs/performance.md).
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_PAETH);
  png_set_compression_strategy(png, Z_RLE);
  png_set_IHDR(png, info, png_uint_32(width), png_uint_32(height), 8,
               channels == 3 ? PNG_COLOR_TYPE_RGB : PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (int r = 0; r < height; ++r) png_write_row(png, const_cast<png_bytep>(gray.data() + size_t(r) * row));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return bytes;
}
}  // namespace

std::string encode_png(int width, int height, std::span<const uint8_t> gray, int level) {
  return encode_png_channels(width, height, gray, level, 1);
}
std::string encode_png_rgb(int width, int height, std::span<const uint8_t> rgb, int level) {
  return encode_png_channels(width, height, rgb, level, 3);
}

void write_png_rgb(const std::string& path, int width, int height, std::span<const uint8_t> rgb, int level) {
  std::string bytes;
  try {
    bytes = encode_png_rgb(width, height, rgb, level);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
  write_file_atomic(path, bytes);
}

void write_png(const std::string& path, int width, int height, std::span<const uint8_t> gray, int level) {
  std::string bytes;
  try {
    bytes = encode_png(width, height, gray, level);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
  write_file_atomic(path, bytes);
}

namespace {
std::string values_le(const std::vector<uint16_t>& raw, int32_t bias) {
  std::string data(raw.size() * 2, '\0');
  for (size_t i = 0; i < raw.size(); ++i) {
    const uint16_t v = uint16_t(int32_t(raw[i]) - bias);  // two's complement for int16
    data[2 * i] = char(v & 0xff);
    data[2 * i + 1] = char(v >> 8);
  }
  return data;
}
std::string pixel_values_le(const Image& img) { return values_le(img.raw, img.bias()); }
}  // namespace

namespace {
std::string npy_header(const std::string& descr, const std::string& shape) {
  std::string header = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': (" + shape + "), }";
  const size_t total = 10 + header.size() + 1;
  header.append((64 - total % 64) % 64, ' ');
  header.push_back('\n');
  std::string out("\x93NUMPY\x01\x00", 8);
  out.push_back(char(header.size() & 0xff));
  out.push_back(char(header.size() >> 8));
  out += header;
  return out;
}
}  // namespace

std::string encode_npy(const Image& img) {
  return npy_header(img.type == ValueType::I16 ? "<i2" : "<u2",
                    std::to_string(img.height) + ", " + std::to_string(img.width)) +
         pixel_values_le(img);
}

std::string encode_npy_f32(int height, int width, int channels, std::span<const float> values) {
  const size_t n = size_t(height) * size_t(width) * size_t(channels);
  if (values.size() != n)
    throw Error("npy", "holds " + std::to_string(values.size()) + " values, needs " + std::to_string(n));
  std::string out = npy_header("<f4", std::to_string(height) + ", " + std::to_string(width) +
                                          (channels == 1 ? "" : ", " + std::to_string(channels)));
  const size_t at = out.size();
  out.resize(at + n * 4);
  std::memcpy(out.data() + at, values.data(), n * 4);  // x86-64: little-endian
  return out;
}

std::string encode_nrrd(const Image& img) {
  std::ostringstream h;
  h << "NRRD0004\n# mipcast projection\ntype: " << (img.type == ValueType::I16 ? "short" : "ushort")
    << "\ndimension: 2\nsizes: " << img.width << " " << img.height << "\nendian: little\nencoding: raw\n";
  if (!img.map.exact) h << "# physical = value * " << img.map.slope << " + " << img.map.intercept << "\n";
  h << "\n";
  return h.str() + pixel_values_le(img);
}

void write_npy(const std::string& path, const Image& img) { write_file_atomic(path, encode_npy(img)); }
void write_nrrd(const std::string& path, const Image& img) { write_file_atomic(path, encode_nrrd(img)); }

void write_nrrd_volume(const std::string& path, const Volume& v) {
  std::ostringstream h;
  h.precision(17);
  h << "NRRD0004\n# mipcast volume: axes toward L, P, S\ntype: " << (v.type == ValueType::I16 ? "short" : "ushort")
    << "\ndimension: 3\nsizes: " << v.dims[0] << " " << v.dims[1] << " " << v.dims[2] << "\nspacings: " << v.spacing[0]
    << " " << v.spacing[1] << " " << v.spacing[2] << "\nendian: little\nencoding: raw\n";
  if (!v.map.exact) h << "# physical = value * " << v.map.slope << " + " << v.map.intercept << "\n";
  h << "\n";
  write_file_atomic(path, h.str() + values_le(v.raw, v.bias()));
}

}  // namespace mipcast
