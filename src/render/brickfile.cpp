// Brick files (.mipc, docs/brickfile.md): the bricked volume as the engine holds it, with its block bounds and
// description, written once and mapped instead of loaded and bricked.
#include "src/render/brickfile.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>
#include <xxhash.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "mipcast/atomic_file.hpp"
#include "mipcast/error.hpp"
#include "mipcast/schedule.hpp"

namespace mipcast {

namespace {

constexpr char kMagic[8] = {'M', 'I', 'P', 'C', 'B', 'R', 'K', '\n'};
constexpr uint32_t kVersion = 1;
constexpr size_t kHeaderBytes = 4096, kAlign = 4096;

// Header fields: byte offsets (little-endian; docs/brickfile.md).
enum Field : size_t {
  kVersionAt = 8,
  kHeaderBytesAt = 12,
  kBlockAt = 16,
  kTypeAt = 20,
  kDimsAt = 24,
  kSpacingAt = 48,
  kSlopeAt = 72,
  kInterceptAt = 80,
  kExactAt = 88,
  kMinAt = 92,
  kMaxAt = 94,
  kTablesAt = 96,
  kTextAt = 112,
  kDataAt = 128,
  kSumTablesAt = 144,
  kSumTextAt = 152,
  kSumDataAt = 160,
  kSumHeaderAt = 168,
};

template <class T>
void put(std::vector<char>& h, size_t at, T v) {
  std::memcpy(h.data() + at, &v, sizeof v);
}
template <class T>
T get(const char* h, size_t at) {
  T v;
  std::memcpy(&v, h + at, sizeof v);
  return v;
}

size_t round_up(size_t n, size_t a) { return (n + a - 1) / a * a; }

uint64_t header_sum(const char* h) {
  std::vector<char> copy(h, h + kHeaderBytes);
  std::memset(copy.data() + kSumHeaderAt, 0, 8);
  return XXH3_64bits(copy.data(), copy.size());
}

// The checksum of n bytes, in pieces so that `progress` (0..1) moves.
uint64_t data_sum(const void* p, size_t n, const std::function<void(double)>& progress) {
  XXH3_state_t* st = XXH3_createState();
  if (!st) throw MemoryError("brick file: no memory for the checksum");
  XXH3_64bits_reset(st);
  constexpr size_t kPiece = size_t(64) << 20;
  for (size_t at = 0; at < n; at += kPiece) {
    XXH3_64bits_update(st, static_cast<const char*>(p) + at, std::min(kPiece, n - at));
    if (progress) progress(double(std::min(n, at + kPiece)) / double(std::max<size_t>(n, 1)));
  }
  const uint64_t s = XXH3_64bits_digest(st);
  XXH3_freeState(st);
  return s;
}

// The checksum of n bytes of a file from `offset`, read a piece at a time (no mapping: a read copies from the page
// cache faster than faulting its pages in one by one).
uint64_t file_sum(int fd, size_t offset, size_t n, const std::function<void(double)>& progress,
                  const std::string& name) {
  XXH3_state_t* st = XXH3_createState();
  if (!st) throw MemoryError("brick file: no memory for the checksum");
  XXH3_64bits_reset(st);
  std::vector<char> piece(size_t(4) << 20);
  for (size_t at = 0; at < n;) {
    const ssize_t got = ::pread(fd, piece.data(), std::min(piece.size(), n - at), off_t(offset + at));
    if (got <= 0) {
      XXH3_freeState(st);
      throw Error(name + ": read failed: " + (got == 0 ? std::string("end of file") : std::strerror(errno)));
    }
    XXH3_64bits_update(st, piece.data(), size_t(got));
    at += size_t(got);
    if (progress && (at % (size_t(256) << 20) < size_t(got) || at == n)) progress(double(at) / double(n));
  }
  const uint64_t s = XXH3_64bits_digest(st);
  XXH3_freeState(st);
  return s;
}

}  // namespace

bool is_brick_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  char m[8] = {};
  const bool ok = ::read(fd, m, 8) == 8 && std::memcmp(m, kMagic, 8) == 0;
  ::close(fd);
  return ok;
}

struct BrickFileWriter::Impl {
  AtomicFile out;
  BrickedVolume shape;  // B, dims, nblocks, block_elems (no data)
  VolumeInfo info;
  std::string description;
  size_t nb = 0, tables_at = 0, text_at = 0, data_at = 0, data_elems = 0;
  explicit Impl(const std::string& path) : out(path) {}
  void pwrite_all(const void* p, size_t n, size_t at) {
    const char* c = static_cast<const char*>(p);
    while (n > 0) {
      const ssize_t w = ::pwrite(out.fd(), c, n, off_t(at));
      if (w <= 0) throw Error(out.path() + ": write failed: " + std::strerror(errno));
      c += w, n -= size_t(w), at += size_t(w);
    }
  }
};

BrickFileWriter::BrickFileWriter(const std::string& path, const VolumeInfo& info, int B, const std::string& description)
    : impl_(std::make_unique<Impl>(path)) {
  Impl& m = *impl_;
  check_block_edge(B);
  check_dims("volume", info.dims, 0, ~size_t(0));
  m.info = info;
  m.description = description;
  m.shape.B = B;
  m.shape.dims = info.dims;
  for (int a = 0; a < 3; ++a) m.shape.nblocks[a] = block_layers(info.dims[a], B);
  m.shape.count = m.shape.nblocks;
  const int64_t E = B + 1;
  m.shape.block_elems = size_t(E * E * E);
  m.nb = size_t(m.shape.nblocks[0] * m.shape.nblocks[1] * m.shape.nblocks[2]);
  m.tables_at = kHeaderBytes;
  m.text_at = m.tables_at + m.nb * 4;
  m.data_at = round_up(m.text_at + description.size(), kAlign);
  m.data_elems = m.nb * m.shape.block_elems + size_t(2 * E * E + 256);
  // Room for the file on its disk (it is made sparse, so a full disk would show only while writing).
  const size_t bytes = m.data_at + m.data_elems * 2;
  std::string dir = std::filesystem::path(m.out.path()).parent_path().string();
  struct statvfs fs {};
  if (::statvfs(dir.empty() ? "." : dir.c_str(), &fs) == 0 && uint64_t(fs.f_bavail) * fs.f_frsize < bytes)
    throw Error(path + ": needs " + std::to_string(bytes) + " bytes of disk space, " + (dir.empty() ? "." : dir) +
                " has " + std::to_string(uint64_t(fs.f_bavail) * fs.f_frsize) + " free");
  // The whole length at once: blocks not written yet, and the padding, read as zeros.
  if (::ftruncate(m.out.fd(), off_t(m.data_at + m.data_elems * 2)) != 0)
    throw Error(path + ": cannot make a file of " + std::to_string(m.data_at + m.data_elems * 2) +
                " bytes: " + std::strerror(errno));
}

BrickFileWriter::~BrickFileWriter() = default;

std::string BrickFileWriter::temporary_path() const { return impl_->out.temporary_path(); }

void BrickFileWriter::write_block(size_t b, const uint16_t* voxels) {
  Impl& m = *impl_;
  if (b >= m.nb) throw Error("brick file", "block " + std::to_string(b) + " out of range");
  m.pwrite_all(voxels, m.shape.block_elems * 2, m.data_at + b * m.shape.block_elems * 2);
}

void BrickFileWriter::set_range(uint16_t min_raw, uint16_t max_raw) {
  impl_->info.min_raw = min_raw;
  impl_->info.max_raw = max_raw;
}

void BrickFileWriter::finish(const std::vector<uint16_t>& block_min, const std::vector<uint16_t>& block_max,
                             const std::function<void(double)>& progress, const uint16_t* data, bool commit) {
  Impl& m = *impl_;
  const VolumeInfo& info = m.info;
  if (block_min.size() != m.nb || block_max.size() != m.nb) throw Error("brick file", "block tables of the wrong size");
  std::vector<char> tables(m.nb * 4);
  std::memcpy(tables.data(), block_min.data(), m.nb * 2);
  std::memcpy(tables.data() + m.nb * 2, block_max.data(), m.nb * 2);
  uint64_t sum = 0;
  if (data) {
    sum = data_sum(data, m.data_elems * 2, progress);
  } else {  // read back what was written (blocks may have come in any order)
    sum = file_sum(m.out.fd(), m.data_at, m.data_elems * 2, progress, m.out.path());
  }
  std::vector<char> h(kHeaderBytes, 0);
  std::memcpy(h.data(), kMagic, 8);
  put<uint32_t>(h, kVersionAt, kVersion);
  put<uint32_t>(h, kHeaderBytesAt, uint32_t(kHeaderBytes));
  put<uint32_t>(h, kBlockAt, uint32_t(m.shape.B));
  put<uint32_t>(h, kTypeAt, info.type == ValueType::I16 ? 1 : 0);
  for (int a = 0; a < 3; ++a) {
    put<int64_t>(h, kDimsAt + 8 * size_t(a), info.dims[a]);
    put<double>(h, kSpacingAt + 8 * size_t(a), info.spacing[a]);
  }
  put<double>(h, kSlopeAt, info.map.slope);
  put<double>(h, kInterceptAt, info.map.intercept);
  put<uint32_t>(h, kExactAt, info.map.exact ? 1 : 0);
  put<uint16_t>(h, kMinAt, info.min_raw);
  put<uint16_t>(h, kMaxAt, info.max_raw);
  put<uint64_t>(h, kTablesAt, m.tables_at);
  put<uint64_t>(h, kTablesAt + 8, tables.size());
  put<uint64_t>(h, kTextAt, m.text_at);
  put<uint64_t>(h, kTextAt + 8, m.description.size());
  put<uint64_t>(h, kDataAt, m.data_at);
  put<uint64_t>(h, kDataAt + 8, m.data_elems);
  put<uint64_t>(h, kSumTablesAt, XXH3_64bits(tables.data(), tables.size()));
  put<uint64_t>(h, kSumTextAt, XXH3_64bits(m.description.data(), m.description.size()));
  put<uint64_t>(h, kSumDataAt, sum);
  put<uint64_t>(h, kSumHeaderAt, header_sum(h.data()));
  m.pwrite_all(tables.data(), tables.size(), m.tables_at);
  m.pwrite_all(m.description.data(), m.description.size(), m.text_at);
  m.pwrite_all(h.data(), h.size(), 0);
  if (commit) m.out.commit();
}

struct BrickFileBuilder::Impl {
  BrickFileWriter writer;
  int B;
  size_t memory_limit;
  std::vector<uint16_t> block_min, block_max;
  uint16_t min_raw = 65535, max_raw = 0;
  BrickedVolume whole;  // a part that was the whole volume, kept for its checksum
  Impl(const std::string& path, const VolumeInfo& info, int B, const std::string& description, size_t memory_limit)
      : writer(path, info, B, description), B(B), memory_limit(memory_limit) {
    size_t nb = 1;
    for (int a = 0; a < 3; ++a) nb *= size_t(block_layers(info.dims[a], B));
    block_min.assign(nb, 0);
    block_max.assign(nb, 0);
  }
};

BrickFileBuilder::BrickFileBuilder(const std::string& path, const VolumeInfo& whole, int block,
                                   const std::string& description, size_t memory_limit)
    : impl_(std::make_unique<Impl>(path, whole, block, description, memory_limit)) {}

BrickFileBuilder::~BrickFileBuilder() = default;

void BrickFileBuilder::add(Volume&& part, const PartPlace& place, const std::function<void(double)>& progress) {
  Impl& m = *impl_;
  m.whole = BrickedVolume();
  const bool is_whole = place.whole_dims == std::array<int64_t, 3>{0, 0, 0} ||
                        (place.whole_dims == part.dims && place.origin == std::array<int64_t, 3>{0, 0, 0});
  BrickedVolume bv;
  if (is_whole) {
    bv = BrickedVolume::build(part, m.B, progress);
    part = Volume();
  } else {
    BrickSource src = source_of(part);
    src.consume = &part;
    src.place = place;
    bv = BrickedVolume::build(src, m.B, m.memory_limit, progress);
  }
  if (bv.nblocks[0] * bv.nblocks[1] * bv.nblocks[2] != int64_t(m.block_min.size()))
    throw Error("brick file", "a part of another volume's shape");
  for (size_t b : bv.stored()) {
    m.writer.write_block(b, bv.block(b));
    m.block_min[b] = bv.block_min[b];
    m.block_max[b] = bv.block_max[b];
  }
  m.min_raw = std::min(m.min_raw, bv.min_raw);
  m.max_raw = std::max(m.max_raw, bv.max_raw);
  if (is_whole) m.whole = std::move(bv);
}

uint16_t BrickFileBuilder::min_raw() const { return impl_->min_raw; }
uint16_t BrickFileBuilder::max_raw() const { return impl_->max_raw; }

void BrickFileBuilder::finish(bool commit, const std::function<void(double)>& progress) {
  Impl& m = *impl_;
  m.writer.set_range(m.min_raw, m.max_raw);
  m.writer.finish(m.block_min, m.block_max, progress, m.whole.data.data(), commit);
}

std::string BrickFileBuilder::temporary_path() const { return impl_->writer.temporary_path(); }

void write_brick_file(const std::string& path, const BrickedVolume& bv, const VolumeInfo& info,
                      const std::string& description, const std::function<void(double)>& progress) {
  if (bv.first != std::array<int64_t, 3>{0, 0, 0} || bv.count != bv.nblocks)
    throw Error("brick file", "holds whole volumes, not parts");
  VolumeInfo vi = info;
  vi.min_raw = bv.min_raw;
  vi.max_raw = bv.max_raw;
  BrickFileWriter w(path, vi, bv.B, description);
  auto half = [&](double f) {
    if (progress) progress(f / 2);
  };
  const size_t nb = bv.block_min.size();
  for (size_t b = 0; b < nb; ++b) {
    w.write_block(b, bv.block(b));
    if (progress && b % 64 == 0) progress(0.5 * double(b + 1) / double(nb));
  }
  if (const MappingWatch* watch = bv.data.watch()) watch->check();  // the blocks written were the file's
  w.finish(
      bv.block_min, bv.block_max, [&](double f) { half(1 + f); }, bv.data.data(), true);
}

BrickFile open_brick_file(const std::string& path, const std::function<void(double)>& progress, size_t memory_limit) {
  auto fail = [&](const std::string& what) { return Error(path + ": not a valid brick file: " + what); };
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(path + ": " + (errno == ENOENT ? "no such file or directory" : std::strerror(errno)));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (fstat(fd, &st) != 0) throw Error(path + ": " + std::strerror(errno));
  const size_t size = size_t(st.st_size);
  std::vector<char> h(kHeaderBytes);
  if (size < kHeaderBytes || ::pread(fd, h.data(), kHeaderBytes, 0) != ssize_t(kHeaderBytes))
    throw fail("shorter than its header");
  if (std::memcmp(h.data(), kMagic, 8) != 0) throw fail("no brick file signature");
  const uint32_t version = get<uint32_t>(h.data(), kVersionAt);
  if (version != kVersion)
    throw Error(path + ": brick file version " + std::to_string(version) + " (this mipcast reads version " +
                std::to_string(kVersion) + "; make it again with this mipcast)");
  if (get<uint64_t>(h.data(), kSumHeaderAt) != header_sum(h.data())) throw fail("header checksum mismatch");
  BrickFile f;
  VolumeInfo& info = f.info;
  const uint32_t B = get<uint32_t>(h.data(), kBlockAt), type = get<uint32_t>(h.data(), kTypeAt);
  if (get<uint32_t>(h.data(), kHeaderBytesAt) != kHeaderBytes || !valid_block_edge(int(B)) || type > 1)
    throw fail("header fields out of range");
  info.type = type ? ValueType::I16 : ValueType::U16;
  for (int a = 0; a < 3; ++a) {
    info.dims[a] = get<int64_t>(h.data(), kDimsAt + 8 * size_t(a));
    info.spacing[a] = get<double>(h.data(), kSpacingAt + 8 * size_t(a));
    if (!(info.spacing[a] > 0 && info.spacing[a] < 1e6)) throw fail("spacing out of range");
  }
  try {
    check_dims("volume", info.dims, 0, ~size_t(0));
  } catch (const Error& e) {
    throw fail(e.detail());
  }
  info.map.slope = get<double>(h.data(), kSlopeAt);
  info.map.intercept = get<double>(h.data(), kInterceptAt);
  info.map.exact = get<uint32_t>(h.data(), kExactAt) != 0;
  if (!std::isfinite(info.map.slope) || !std::isfinite(info.map.intercept) || info.map.slope == 0)
    throw fail("value mapping out of range");
  info.min_raw = get<uint16_t>(h.data(), kMinAt);
  info.max_raw = get<uint16_t>(h.data(), kMaxAt);
  if (info.min_raw > info.max_raw) throw fail("value range out of order");
  BrickedVolume& bv = f.bricks;
  bv.B = int(B);
  bv.dims = info.dims;
  bv.spacing = info.spacing;
  for (int a = 0; a < 3; ++a) bv.nblocks[a] = block_layers(info.dims[a], bv.B);
  bv.first = {0, 0, 0};
  bv.count = bv.nblocks;
  const int64_t E = B + 1;
  bv.block_elems = size_t(E * E * E);
  const size_t nb = size_t(bv.nblocks[0] * bv.nblocks[1] * bv.nblocks[2]);
  const size_t data_elems = nb * bv.block_elems + size_t(2 * E * E + 256);
  const uint64_t tables_at = get<uint64_t>(h.data(), kTablesAt), tables_bytes = get<uint64_t>(h.data(), kTablesAt + 8);
  const uint64_t text_at = get<uint64_t>(h.data(), kTextAt), text_bytes = get<uint64_t>(h.data(), kTextAt + 8);
  const uint64_t data_at = get<uint64_t>(h.data(), kDataAt), elems = get<uint64_t>(h.data(), kDataAt + 8);
  if (tables_at != kHeaderBytes || tables_bytes != nb * 4 || text_at != tables_at + tables_bytes ||
      text_bytes > (uint64_t(1) << 24) || data_at != round_up(text_at + text_bytes, kAlign) || elems != data_elems)
    throw fail("layout does not match its dims and block edge");
  if (size < data_at + elems * 2)
    throw Error(path + ": cut short: " + std::to_string(size) + " bytes, its header needs " +
                std::to_string(data_at + elems * 2));
  std::vector<char> tables(tables_bytes);
  f.description.resize(text_bytes);
  if (::pread(fd, tables.data(), tables_bytes, off_t(tables_at)) != ssize_t(tables_bytes) ||
      ::pread(fd, f.description.data(), text_bytes, off_t(text_at)) != ssize_t(text_bytes))
    throw Error(path + ": read failed: " + std::strerror(errno));
  if (get<uint64_t>(h.data(), kSumTablesAt) != XXH3_64bits(tables.data(), tables.size()))
    throw fail("block table checksum mismatch");
  if (get<uint64_t>(h.data(), kSumTextAt) != XXH3_64bits(f.description.data(), f.description.size()))
    throw fail("description checksum mismatch");
  bv.block_min.resize(nb);
  bv.block_max.resize(nb);
  std::memcpy(bv.block_min.data(), tables.data(), nb * 2);
  std::memcpy(bv.block_max.data(), tables.data() + nb * 2, nb * 2);
  for (size_t b = 0; b < nb; ++b)
    if (bv.block_min[b] > bv.block_max[b] || bv.block_min[b] < info.min_raw || bv.block_max[b] > info.max_raw)
      throw fail("block bounds outside the volume's range");
  bv.min_raw = info.min_raw;
  bv.max_raw = info.max_raw;
  bv.bias = info.bias();
  if (get<uint64_t>(h.data(), kSumDataAt) != file_sum(fd, data_at, elems * 2, progress, path))
    throw fail("voxel data checksum mismatch");
  // Pages in at once when the file fits in memory with room to spare; else (out of core) as the renderer touches them.
  // Watched against the file as it was checked: a change since then is refused at the first render.
  bv.data = ZeroBuffer::map_file(fd, data_at, elems, path,
                                 elems * 2 < (memory_limit ? memory_limit : available_memory()) / 2, st);
  return f;
}

}  // namespace mipcast
