// Headerless raw volumes: one file or a set of per-slice files, with dims, type and spacing given.
#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>

#include "isolate.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/mapping_watch.hpp"
#include "mipcast/threads.hpp"
#include "readers.hpp"

namespace fs = std::filesystem;

namespace mipcast {

namespace {

struct RawType {
  int bytes = 0;
  bool big_endian = false;
  char kind = 'u';  // u, i, f
};

RawType parse_raw_type(const std::string& s) {
  static const std::regex re(R"((u8|i8|u16|i16|u32|i32|f32|f64)(le|be)?)");
  std::smatch m;
  if (!std::regex_match(s, m, re))
    throw Error("raw type",
                "unknown type '" + s + "' (expected u8, i8, u16le, u16be, i16le, i16be, u32.., i32.., f32.., f64..)");
  RawType t;
  const std::string base = m[1];
  t.kind = base[0];
  t.bytes = std::stoi(base.substr(1)) / 8;
  if (t.bytes > 1 && !m[2].matched) throw Error("raw type", "'" + s + "' needs an endianness suffix (le or be)");
  t.big_endian = m[2] == "be";
  return t;
}

// Natural order: runs of digits compare as numbers ("CThead.2" < "CThead.10").
bool natural_less(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit((unsigned char)a[i]) && std::isdigit((unsigned char)b[j])) {
      size_t i2 = i, j2 = j;
      while (i2 < a.size() && std::isdigit((unsigned char)a[i2])) ++i2;
      while (j2 < b.size() && std::isdigit((unsigned char)b[j2])) ++j2;
      std::string na = a.substr(i, i2 - i), nb = b.substr(j, j2 - j);
      na.erase(0, std::min(na.find_first_not_of('0'), na.size()));
      nb.erase(0, std::min(nb.find_first_not_of('0'), nb.size()));
      if (na.size() != nb.size()) return na.size() < nb.size();
      if (na != nb) return na < nb;
      i = i2;
      j = j2;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

/// Calls f(T{}) with the C++ type of a raw type.
template <class F>
void with_raw_type(const RawType& t, F&& f) {
  switch (t.kind) {
    case 'u':
      if (t.bytes == 1) return f(uint8_t{});
      if (t.bytes == 2) return f(uint16_t{});
      return f(uint32_t{});
    case 'i':
      if (t.bytes == 1) return f(int8_t{});
      if (t.bytes == 2) return f(int16_t{});
      return f(int32_t{});
    default:
      if (t.bytes == 4) return f(float{});
      return f(double{});
  }
}

void swap_bytes(void* p, size_t count, int bytes) {
  unsigned char* b = static_cast<unsigned char*>(p);
  for (size_t i = 0; i < count; ++i, b += bytes) std::reverse(b, b + bytes);
}

/// Slices first .. first + dims[2] - 1 of a volume stored slice after slice from byte `offset` of `file`, read
/// on all cores with one read per slice (pread on one descriptor), converted into `out`.
void read_stored_slices(const std::string& file, uint64_t offset, const RawType& t, int64_t first,
                        const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing, LoadInfo& info,
                        Volume& out, const LoadOptions& opt) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(file + ": cannot open: " + std::strerror(errno));
  struct Close {
    int fd;
    ~Close() { ::close(fd); }
  } close_fd{fd};
  const size_t slice = size_t(dims[0]) * size_t(dims[1]) * size_t(t.bytes);
  with_raw_type(t, [&](auto tag) {
    using T = decltype(tag);
    auto read_slice = [&](int64_t z, T* scratch) -> const T* {
      const uint64_t at = offset + uint64_t(slice) * uint64_t(first + z);
      char* p = reinterpret_cast<char*>(scratch);
      for (size_t done = 0; done < slice;) {
        const ssize_t n = ::pread(fd, p + done, slice - done, off_t(at + done));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) throw Error(file + ": cannot read" + (n < 0 ? std::string(": ") + std::strerror(errno) : ""));
        done += size_t(n);
      }
      if (t.big_endian && sizeof(T) > 1) swap_bytes(scratch, slice / sizeof(T), int(sizeof(T)));
      return scratch;
    };
    slices_to_volume<T>(read_slice, dims, spacing, info, out,
                        SliceOptions{.memory_limit = opt.memory_limit,
                                     .part = bool(opt.part),
                                     .threads = reader_threads(size_t(dims[2])),
                                     .progress = reader_progress(opt)});
  });
}

/// The same from a compressed stream (`compression` "gzip" or "zlib", from byte `start` of `file`) whose decompressed
/// bytes hold the slices from byte `offset`: one stream, decompressed slice by slice into place (a scratch of one
/// slice); the stream is then read to its end, so that a short, corrupt, mismatched (CRC, length) or overlong stream
/// is an Error naming the file.
void read_stream_slices(const std::string& file, const std::string& compression, uint64_t start, uint64_t offset,
                        const RawType& t, int64_t first, const std::array<int64_t, 3>& dims,
                        const std::array<double, 3>& spacing, LoadInfo& info, Volume& out, const LoadOptions& opt) {
  Inflater z(file, start, compression);
  const size_t slice = size_t(dims[0]) * size_t(dims[1]) * size_t(t.bytes);
  // Reads n bytes of the stream into p (nullptr: skips them).
  const auto read = [&](char* p, uint64_t n, const std::string& what) {
    if (z.read(p, n) != n) throw Error(file + ": " + what);
  };
  int64_t at = -1;  // the slice the stream is at (-1: at its start)
  with_raw_type(t, [&](auto tag) {
    using T = decltype(tag);
    auto read_slice = [&](int64_t k, T* scratch) -> const T* {
      // In order; a second pass over the slices (to find the range of float values) starts the stream again.
      if (at > k) {
        z.rewind();
        at = -1;
      }
      if (at < 0) {
        read(nullptr, offset + uint64_t(slice) * uint64_t(first), "cut short before its voxels");
        at = 0;
      }
      read(nullptr, uint64_t(slice) * uint64_t(k - at), "cut short");
      at = k + 1;
      read(reinterpret_cast<char*>(scratch), slice,
           "cut short: its decompressed voxels end within slice " + std::to_string(first + k) + " of the " +
               std::to_string(first + dims[2]) + " read");
      if (t.big_endian && sizeof(T) > 1) swap_bytes(scratch, slice / sizeof(T), int(sizeof(T)));
      return scratch;
    };
    // One thread: the stream is read in order.
    slices_to_volume<T>(
        read_slice, dims, spacing, info, out,
        SliceOptions{
            .memory_limit = opt.memory_limit, .part = bool(opt.part), .threads = 1, .progress = reader_progress(opt)});
  });
  // The rest of the stream, to its end (gzip checks the length and CRC there): a plan of compressed voxels holds all
  // the file's slices, so nothing may follow them.
  if (const uint64_t extra = z.read(nullptr, ~uint64_t(0) >> 1))
    throw Error(file + ": malformed file: its " + compression + " data decompress to " + std::to_string(extra) +
                " bytes more than the header declares");
}

void check_size(const std::string& path, size_t bytes) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) throw Error(path + ": cannot read: " + ec.message());
  if (size != bytes)
    throw Error(path + ": size " + std::to_string(size) + " bytes does not match the " + std::to_string(bytes) +
                " bytes that the raw dims and type need");
}

}  // namespace

std::vector<std::string> natural_sorted_files(const std::string& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.empty() || name[0] == '.') continue;
    if (e.is_regular_file()) files.push_back(e.path().string());
  }
  if (ec) throw Error(dir + ": cannot list directory: " + ec.message());
  std::sort(files.begin(), files.end(), natural_less);
  return files;
}

MappedInput::MappedInput(void* base, size_t length) : base_(base), length_(length) {}

MappedInput::~MappedInput() {
  watch_.reset();  // no longer watched before it goes
  if (base_) munmap(base_, length_);
}

std::unique_ptr<MappedInput> map_input(const std::vector<std::string>& inputs, const LoadOptions& opt) {
  if (inputs.size() != 1 || !opt.raw_dims || opt.raw_type.empty() || !opt.spacing || opt.part) return nullptr;
  const std::string& name = inputs.front();
  std::error_code ec;
  if (!fs::is_regular_file(name, ec)) return nullptr;
  const RawType t = parse_raw_type(opt.raw_type);
  if (t.kind == 'f' || (t.bytes == 2 && t.big_endian) || t.bytes > 2 || (t.bytes == 1 && t.kind == 'i')) return nullptr;
  for (double s : *opt.spacing)
    if (!(s > 0) || !std::isfinite(s) || s > 1e6) throw Error("spacing", "each value must be > 0 mm");
  const auto dims = *opt.raw_dims;
  check_dims(name, dims, 0);
  const size_t bytes = size_t(dims[0]) * size_t(dims[1]) * size_t(dims[2]) * size_t(t.bytes);
  check_size(name, bytes);
  // Bricks that cannot be held beside the mapping: none, so that no page of it is ever resident (out of core reads
  // the file layer by layer instead).
  const size_t voxels = bytes / size_t(t.bytes);
  if (voxels * sizeof(uint16_t) > (opt.memory_limit ? opt.memory_limit : available_memory())) return nullptr;
  const int fd = ::open(name.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(name + ": cannot open: " + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (fstat(fd, &st) != 0) throw Error(name + ": cannot open: " + std::strerror(errno));
  if (size_t(st.st_size) != bytes) check_size(name, bytes);  // changed since the check above: its error
  // Every page at once (one call instead of a fault per page): they are the file's page cache, no fresh memory.
  void* p = mmap(nullptr, bytes, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
  if (p == MAP_FAILED) throw Error(name + ": cannot map " + std::to_string(bytes) + " bytes");
  auto m = std::make_unique<MappedInput>(p, bytes);
  // Bricking from the mapping reads zeros for what the file loses meanwhile, and then throws (mapping_watch.hpp).
  m->watch_ = std::make_unique<MappingWatch>(p, bytes, fd, st, name);
  VolumeBuffer& b = m->buffer;
  b.data = p;
  b.type = t.bytes == 1 ? ScalarType::U8 : t.kind == 'i' ? ScalarType::I16 : ScalarType::U16;
  b.dims = dims;
  b.spacing = *opt.spacing;
  b.bytes = bytes;
  LoadInfo& info = m->info;
  info.format = "raw";
  info.has_orientation = false;
  info.slice_count = int(dims[2]);
  info.dims_as_read = dims;
  info.spacing_as_read = *opt.spacing;
  info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  info.stored_type = opt.raw_type;
  snap_orientation(info);
  return m;
}

Loaded read_raw(const std::vector<std::string>& inputs, const LoadOptions& opt) {
  const std::string& name = inputs.front();
  if (!opt.raw_dims) throw Error("raw dims", name + ": raw input needs its dims X,Y,Z");
  if (opt.raw_type.empty()) throw Error("raw type", name + ": raw input needs its voxel type (e.g. u16be)");
  if (!opt.spacing) throw Error("spacing", name + ": raw input needs its spacing SX,SY,SZ");
  const RawType t = parse_raw_type(opt.raw_type);
  const auto dims = *opt.raw_dims;
  Loaded out;
  LoadInfo& info = out.info;
  const SliceRange r = choose_slices(name, dims, size_t(t.bytes), info, opt);  // file axes are canonical
  out.place = r.place;

  std::vector<std::string> files;
  if (inputs.size() > 1) {
    files = inputs;
  } else if (fs::is_directory(name)) {
    files = natural_sorted_files(name);
    if (files.empty()) throw Error(name + ": directory holds no files");
  } else {
    files = {name};
  }
  // Only the slices of the part: at their offset in one file, or their own files.
  const size_t slice = size_t(dims[0]) * size_t(dims[1]) * size_t(t.bytes);
  if (files.size() == 1) {
    check_size(files[0], slice * size_t(dims[2]));
  } else {
    if (files.size() != size_t(dims[2]))
      throw Error(name + ": " + std::to_string(files.size()) + " slice files but the raw dims give " +
                  std::to_string(dims[2]) + " slices");
    for (const auto& f : files) check_size(f, slice);
  }

  info.format = "raw";
  info.has_orientation = false;
  info.slice_count = int(files.size());
  info.dims_as_read = dims;
  info.spacing_as_read = *opt.spacing;
  info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  info.stored_type = opt.raw_type;
  snap_orientation(info);
  // Slice by slice into the volume (a slice of memory per core besides it): each read into the conversion's
  // scratch. A single file on all cores; per-slice files are opened in turn.
  if (files.size() == 1) {
    read_stored_slices(files[0], 0, t, r.first, r.dims, *opt.spacing, info, out.volume, opt);
    return out;
  }
  std::ifstream in;
  with_raw_type(t, [&](auto tag) {
    using T = decltype(tag);
    auto read_slice = [&](int64_t z, T* scratch) -> const T* {
      const std::string& f = files[size_t(r.first + z)];
      in.close();
      in.clear();
      in.open(f, std::ios::binary);
      if (!in || !in.read(reinterpret_cast<char*>(scratch), std::streamsize(slice))) throw Error(f + ": cannot read");
      if (t.big_endian && sizeof(T) > 1) swap_bytes(scratch, slice / sizeof(T), int(sizeof(T)));
      return scratch;
    };
    slices_to_volume<T>(
        read_slice, r.dims, *opt.spacing, info, out.volume,
        SliceOptions{
            .memory_limit = opt.memory_limit, .part = bool(opt.part), .threads = 1, .progress = reader_progress(opt)});
  });
  return out;
}

void read_voxel_plan(const VoxelPlan& plan, Loaded& l, const LoadOptions& opt) {
  if (!plan.compression.empty())
    return read_stream_slices(plan.file, plan.compression, plan.stream_start, plan.offset, parse_raw_type(plan.type),
                              plan.first, plan.dims, plan.spacing, l.info, l.volume, opt);
  read_stored_slices(plan.file, plan.offset, parse_raw_type(plan.type), plan.first, plan.dims, plan.spacing, l.info,
                     l.volume, opt);
}

}  // namespace mipcast
