// Bricks: the volume as cache-sized blocks of (B + 1)^3 voxels with one voxel of overlap, stored contiguously, with
// each block's minimum and maximum; built from a volume, a buffer or the layers of a part, in memory, in a file's
// pages or in zero-filled pages straight from the operating system.
#include "src/render/bricks.hpp"

#include <emmintrin.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <sys/uio.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>

#include "mipcast/error.hpp"
#include "mipcast/schedule.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {

ZeroBuffer::ZeroBuffer(size_t elems) : n_(elems) {
  if (elems == 0) return;
  void* p = mmap(nullptr, elems * sizeof(uint16_t), PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (p == MAP_FAILED) throw MemoryError("bricked volume: cannot map " + std::to_string(elems * 2) + " bytes");
  p_ = static_cast<uint16_t*>(p);
  // Huge pages where the system allows them: on a virtual machine a fresh page's first write costs far more than
  // the copy into it, and a huge page takes one such cost for 512 small ones (docs/performance.md, "Bricking").
  madvise(p, elems * sizeof(uint16_t), MADV_HUGEPAGE);
}

ZeroBuffer ZeroBuffer::map_file(int fd, size_t offset, size_t elems, const std::string& name, bool populate,
                                const struct stat& as_mapped) {
  ZeroBuffer b;
  if (elems == 0) return b;
  void* p = mmap(nullptr, elems * sizeof(uint16_t), PROT_READ, MAP_PRIVATE | (populate ? MAP_POPULATE : 0), fd,
                 off_t(offset));
  if (p == MAP_FAILED) throw Error(name + ": cannot map " + std::to_string(elems * 2) + " bytes");
  b.p_ = static_cast<uint16_t*>(p);
  b.n_ = elems;
  b.watch_ = std::make_unique<MappingWatch>(p, elems * sizeof(uint16_t), fd, as_mapped, name);
  return b;
}

ZeroBuffer::~ZeroBuffer() {
  watch_.reset();  // no longer watched before it goes
  if (p_) munmap(p_, n_ * sizeof(uint16_t));
}

// Releases the physical pages wholly inside each [begin, end) range (their contents become zero); the buffer itself
// stays allocated and is freed as usual. One process_madvise call takes all the ranges with one TLB flush, where a
// madvise call per range flushes each time (an interrupt to every core running this process). Kernels without it
// (before Linux 5.10, or refusing MADV_DONTNEED there) get one madvise per range.
void release_pages(const std::vector<std::pair<const void*, const void*>>& ranges) {
  const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  std::vector<iovec> iov;
  for (const auto& [begin, end] : ranges) {
    const uintptr_t a = (uintptr_t(begin) + page - 1) / page * page, b = uintptr_t(end) / page * page;
    if (b > a) iov.push_back({reinterpret_cast<void*>(a), b - a});
  }
  if (iov.empty()) return;
  static std::atomic<bool> batched{true};
#ifdef SYS_process_madvise
  const int self = batched ? int(syscall(SYS_pidfd_open, getpid(), 0)) : -1;
  size_t done = 0;
  while (self >= 0 && done < iov.size()) {
    const size_t n = std::min<size_t>(iov.size() - done, 512);  // at most UIO_MAXIOV (1024) a call
    size_t bytes = 0;
    for (size_t k = done; k < done + n; ++k) bytes += iov[k].iov_len;
    if (syscall(SYS_process_madvise, self, &iov[done], n, MADV_DONTNEED, 0) != long(bytes)) break;
    done += n;
  }
  if (self >= 0) close(self);
  if (done == iov.size()) return;
#endif
  batched = false;
  for (const iovec& r : iov) madvise(r.iov_base, r.iov_len, MADV_DONTNEED);
}

namespace {

// Asks for the pages of [begin, begin + elems) at once, before they are written: one system call instead
// of a page fault per page, which costs more on a virtual machine (bricking the 512x512x376 phantom:
// 778 ms against 954 here). Pages outside the range (unused parts of edge blocks) stay unallocated. A kernel
// without MADV_POPULATE_WRITE (before Linux 5.14) refuses it, and the pages fault in as before.
void populate(uint16_t* begin, size_t elems) {
#ifdef MADV_POPULATE_WRITE
  const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  const uintptr_t a = uintptr_t(begin) / page * page, b = (uintptr_t(begin + elems) + page - 1) / page * page;
  madvise(reinterpret_cast<void*>(a), b - a, MADV_POPULATE_WRITE);
#else
  (void)begin;
  (void)elems;
#endif
}

}  // namespace

namespace {

// Min and max of raw values, kept as signed 16-bit lanes of value ^ 0x8000 (SSE2 has signed 16-bit min and max only).
struct MinMax {
  __m128i lo = _mm_set1_epi16(int16_t(0x7fff)), hi = _mm_set1_epi16(int16_t(-0x8000));
  void add(__m128i biased) {
    lo = _mm_min_epi16(lo, biased);
    hi = _mm_max_epi16(hi, biased);
  }
  std::pair<uint16_t, uint16_t> get(uint16_t mn, uint16_t mx) const {
    alignas(16) int16_t l[8], h[8];
    _mm_store_si128(reinterpret_cast<__m128i*>(l), lo);
    _mm_store_si128(reinterpret_cast<__m128i*>(h), hi);
    for (int i = 0; i < 8; ++i) {
      mn = std::min(mn, uint16_t(uint16_t(l[i]) ^ 0x8000u));
      mx = std::max(mx, uint16_t(uint16_t(h[i]) ^ 0x8000u));
    }
    return {mn, mx};
  }
};

// Transposes 8 rows of 8 16-bit values in place: r[i] lane j becomes r[j] lane i.
inline void transpose8x8(__m128i r[8]) {
  __m128i a[8], b[8];
  for (int i = 0; i < 4; ++i) {
    a[2 * i] = _mm_unpacklo_epi16(r[2 * i], r[2 * i + 1]);
    a[2 * i + 1] = _mm_unpackhi_epi16(r[2 * i], r[2 * i + 1]);
  }
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j) {
      b[4 * i + j] = _mm_unpacklo_epi32(a[4 * i + j], a[4 * i + j + 2]);
      b[4 * i + j + 2] = _mm_unpackhi_epi32(a[4 * i + j], a[4 * i + j + 2]);
    }
  // b[0]: rows 0-3 of columns 0,1; b[2]: columns 2,3; b[1]: columns 4,5; b[3]: columns 6,7 (rows 4-7 in b[4..7]).
  const int order[4] = {0, 2, 1, 3};
  for (int k = 0; k < 4; ++k) {
    r[2 * k] = _mm_unpacklo_epi64(b[order[k]], b[order[k] + 4]);
    r[2 * k + 1] = _mm_unpackhi_epi64(b[order[k]], b[order[k] + 4]);
  }
}

// Copies the voxels of block (bx, by, bz) into dst (z fastest) as raw values, returning their min and max. The
// source has x fastest, so each y row of the block is a transpose of x and z, done in tiles of 8x8 voxels (scalar
// at the block's remainders). `flip` turns int16 values into raw ones (value + 32768 is value ^ 0x8000).
template <class T>
std::pair<uint16_t, uint16_t> copy_block(const T* src, const std::array<int64_t, 3>& dims, const int64_t o[3],
                                         const int64_t e[3], int64_t E, uint16_t* dst) {
  constexpr uint16_t flip = std::is_same_v<T, int16_t> ? 0x8000 : 0;
  auto to_raw = [](T v) { return uint16_t(uint16_t(v) ^ flip); };
  const size_t plane = size_t(dims[0] * dims[1]);
  uint16_t mn = 65535, mx = 0;
  MinMax mm;
  const int64_t z8 = sizeof(T) == 2 ? e[2] / 8 * 8 : 0, x8 = sizeof(T) == 2 ? e[0] / 8 * 8 : 0;
  const __m128i bias = _mm_set1_epi16(int16_t(uint16_t(flip ^ 0x8000)));  // to the biased signed form of raw
  const __m128i unbias = _mm_set1_epi16(int16_t(-0x8000));
  for (int64_t y = 0; y < e[1]; ++y) {
    const T* row0 = src + size_t(o[2]) * plane + size_t((o[1] + y) * dims[0] + o[0]);
    uint16_t* d0 = dst + y * E;
    if constexpr (sizeof(T) == 2) {
      for (int64_t z = 0; z < z8; z += 8)
        for (int64_t x = 0; x < x8; x += 8) {
          __m128i r[8];
          for (int i = 0; i < 8; ++i) {
            const __m128i v = _mm_xor_si128(
                _mm_loadu_si128(reinterpret_cast<const __m128i*>(row0 + size_t(z + i) * plane + size_t(x))), bias);
            mm.add(v);
            r[i] = _mm_xor_si128(v, unbias);
          }
          transpose8x8(r);
          for (int j = 0; j < 8; ++j) _mm_storeu_si128(reinterpret_cast<__m128i*>(d0 + (x + j) * E * E + z), r[j]);
        }
    }
    for (int64_t z = 0; z < e[2]; ++z) {
      const T* row = row0 + size_t(z) * plane;
      for (int64_t x = z < z8 ? x8 : 0; x < e[0]; ++x) {
        const uint16_t r = to_raw(row[x]);
        d0[x * E * E + z] = r;
        mn = std::min(mn, r);
        mx = std::max(mx, r);
      }
    }
  }
  return mm.get(mn, mx);
}

}  // namespace

BrickSource source_of(const Volume& v) {
  BrickSource s;
  s.data = v.raw.data();
  s.type = v.type == ValueType::I16 ? ScalarType::I16 : ScalarType::U16;
  s.dims = v.dims;
  s.spacing = v.spacing;
  return s;
}

BrickSource source_of(const VolumeBuffer& buf) {
  BrickSource s;
  s.data = buf.data;
  s.type = buf.type;
  s.raw = false;
  s.dims = buf.dims;
  s.spacing = buf.spacing;
  return s;
}

BrickedVolume BrickedVolume::build(const Volume& v, int B, const std::function<void(double)>& progress) {
  return build(source_of(v), B, 0, progress);
}

std::vector<size_t> BrickedVolume::stored() const {
  std::vector<size_t> out;
  out.reserve(size_t(count[0] * count[1] * count[2]));
  for (int64_t bz = first[2]; bz < first[2] + count[2]; ++bz)
    for (int64_t by = first[1]; by < first[1] + count[1]; ++by)
      for (int64_t bx = first[0]; bx < first[0] + count[0]; ++bx) out.push_back(block_index(bx, by, bz));
  return out;
}

namespace {

// The blocks of the whole volume `dims` (edge B) that a part at `origin` of `part_dims` stores, per axis: from its
// first plane up to the block that starts at its last plane (that one is the next part's), or to the whole's last
// block. Throws Error when the part is not on the block grid.
void part_blocks(const std::array<int64_t, 3>& dims, int B, const std::array<int64_t, 3>& origin,
                 const std::array<int64_t, 3>& part_dims, std::array<int64_t, 3>& first,
                 std::array<int64_t, 3>& count) {
  for (int a = 0; a < 3; ++a) {
    const int64_t n = block_layers(dims[a], B), end = origin[a] + part_dims[a];
    if (origin[a] < 0 || end > dims[a] || origin[a] % B != 0 || (end != dims[a] && (end - 1) % B != 0))
      throw Error("part", "axis " + std::to_string(a) + ": planes " + std::to_string(origin[a]) + ".." +
                              std::to_string(end - 1) + " of " + std::to_string(dims[a]) +
                              " are not on the block grid (see split_planes)");
    first[a] = origin[a] / B;
    count[a] = (end == dims[a] ? n : (end - 1) / B) - first[a];
  }
}

}  // namespace

BrickedVolume BrickedVolume::allocate(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                                      ScalarType type, int B, const std::array<int64_t, 3>& first,
                                      const std::array<int64_t, 3>& count, size_t limit) {
  check_block_edge(B);
  BrickedVolume bv;
  bv.B = B;
  bv.dims = dims;
  bv.spacing = spacing;
  bv.first = first;
  bv.count = count;
  for (int a = 0; a < 3; ++a) bv.nblocks[a] = block_layers(dims[a], B);
  const int64_t E = B + 1;
  bv.block_elems = size_t(E * E * E);
  const size_t nb = size_t(bv.nblocks[0] * bv.nblocks[1] * bv.nblocks[2]);
  const size_t ns = size_t(count[0] * count[1] * count[2]);
  // Padding after the last block: a neighbour read with weight 0 may reach one row or plane past a block,
  // and the column kernel loads whole vectors of a z line.
  const size_t pad = size_t(2 * E * E + 256);
  const size_t bytes = (ns * bv.block_elems + pad) * sizeof(uint16_t);
  const size_t lim = limit ? limit : available_memory();
  if (bytes > lim)
    throw MemoryError("bricked volume: needs " + std::to_string(bytes) + " bytes, more than the memory limit of " +
                      std::to_string(lim) + " bytes");
  bv.data = ZeroBuffer(ns * bv.block_elems + pad);
  bv.block_min.assign(nb, 0);
  bv.block_max.assign(nb, 0);
  bv.bias = type == ScalarType::I16 ? 32768 : 0;
  bv.min_raw = 65535;
  bv.max_raw = 0;
  return bv;
}

BrickedVolume BrickedVolume::whole(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                                   ScalarType type, int B, size_t limit) {
  check_dims("volume", dims, 0, limit);
  std::array<int64_t, 3> count{};
  for (int a = 0; a < 3; ++a) count[a] = block_layers(dims[a], B);
  return allocate(dims, spacing, type, B, {0, 0, 0}, count, limit);
}

BrickedVolume BrickedVolume::build(const BrickSource& src, int B, size_t limit,
                                   const std::function<void(double)>& progress) {
  check_block_edge(B);
  check_dims("volume", src.dims, 0, limit);
  const bool part = src.place.whole_dims[0] != 0;
  const std::array<int64_t, 3> dims = part ? src.place.whole_dims : src.dims;
  std::array<int64_t, 3> first{}, count{};
  part_blocks(dims, B, part ? src.place.origin : std::array<int64_t, 3>{0, 0, 0}, src.dims, first, count);
  BrickedVolume bv = allocate(dims, src.spacing, src.type, B, first, count, limit);
  bv.fill(src, progress);
  return bv;
}

void BrickedVolume::fill(const BrickSource& src, const std::function<void(double)>& progress) {
  const bool part = src.place.whole_dims[0] != 0;
  const std::array<int64_t, 3> origin = part ? src.place.origin : std::array<int64_t, 3>{0, 0, 0};
  if ((part ? src.place.whole_dims : src.dims) != dims) throw Error("part", "belongs to a volume of other dims");
  std::array<int64_t, 3> pf{}, pc{};
  part_blocks(dims, B, origin, src.dims, pf, pc);
  for (int a = 0; a < 3; ++a)
    if (pf[a] < first[a] || pf[a] + pc[a] > first[a] + count[a])
      throw Error("part", "its blocks on axis " + std::to_string(a) + " are not stored here");
  const int64_t E = B + 1;
  const size_t plane = size_t(src.dims[0] * src.dims[1]);
  // The source's pages to give back as bands are done: a consumed volume's, or a mapping's (src.give_back).
  const size_t elem = src.raw || src.type != ScalarType::U8 ? 2 : 1;
  const char* consumed = src.consume     ? reinterpret_cast<const char*>(src.consume->raw.data())
                         : src.give_back ? static_cast<const char*>(src.data)
                                         : nullptr;
  uint16_t mn = min_raw, mx = max_raw;
  // Band by band (z slab, then y): a consumed volume gives back each band's rows once no later band reads
  // them, so the blocks and the rest of the volume never add up to much more than one volume. o: the block's
  // first voxel in the source.
  for (int64_t bz = pf[2]; bz < pf[2] + pc[2]; ++bz)
    for (int64_t by = pf[1]; by < pf[1] + pc[1]; ++by) {
      parallel_for_each(pf[0], pf[0] + pc[0], [&](int64_t bx) {
        const size_t b = block_index(bx, by, bz);
        const int64_t o[3] = {bx * B - origin[0], by * B - origin[1], bz * B - origin[2]};
        const int64_t e[3] = {std::min(E, src.dims[0] - o[0]), std::min(E, src.dims[1] - o[1]),
                              std::min(E, src.dims[2] - o[2])};
        uint16_t* dst = block(b);  // z fastest, then y, then x
        populate(dst, size_t(e[0] * E * E));
        std::pair<uint16_t, uint16_t> r;
        if (src.raw || src.type == ScalarType::U16)
          r = copy_block(static_cast<const uint16_t*>(src.data), src.dims, o, e, E, dst);
        else if (src.type == ScalarType::I16)
          r = copy_block(static_cast<const int16_t*>(src.data), src.dims, o, e, E, dst);
        else
          r = copy_block(static_cast<const uint8_t*>(src.data), src.dims, o, e, E, dst);
        block_min[b] = r.first;
        block_max[b] = r.second;
      });
      for (int64_t bx = pf[0]; bx < pf[0] + pc[0]; ++bx) {
        mn = std::min(mn, block_min[block_index(bx, by, bz)]);
        mx = std::max(mx, block_max[block_index(bx, by, bz)]);
      }
      const int64_t row = (bz - pf[2]) * pc[1] + by - pf[1] + 1;
      if (progress) progress(double(row) / double(pc[1] * pc[2]));
      if (!consumed) continue;
      const int64_t z0 = bz * B - origin[2], y0 = by * B - origin[1];
      const int64_t z_end = bz + 1 < pf[2] + pc[2] ? z0 + B : src.dims[2];
      // From the start of each plane, so that a page straddling two bands goes once both are done.
      const int64_t y_end = by + 1 < pf[1] + pc[1] ? y0 + B : src.dims[1];
      std::vector<std::pair<const void*, const void*>> ranges;
      for (int64_t z = z0; z < z_end; ++z)
        ranges.emplace_back(consumed + size_t(z) * plane * elem,
                            consumed + (size_t(z) * plane + size_t(y_end * src.dims[0])) * elem);
      release_pages(ranges);
    }
  // A source mapped from a file that changed meanwhile (mapping_watch.hpp) gave zeros for what the file lost.
  check_mappings(src.data, plane * size_t(src.dims[2]) * elem);
  min_raw = mn;
  max_raw = mx;
}

std::vector<size_t> BrickedVolume::part_block_indices(const BrickSource& src) const {
  const bool part = src.place.whole_dims[0] != 0;
  std::array<int64_t, 3> pf{}, pc{};
  part_blocks(dims, B, part ? src.place.origin : std::array<int64_t, 3>{0, 0, 0}, src.dims, pf, pc);
  std::vector<size_t> out;
  for (int64_t bz = pf[2]; bz < pf[2] + pc[2]; ++bz)
    for (int64_t by = pf[1]; by < pf[1] + pc[1]; ++by)
      for (int64_t bx = pf[0]; bx < pf[0] + pc[0]; ++bx) out.push_back(block_index(bx, by, bz));
  return out;
}

void BrickedVolume::make_unsigned() {
  if (bias != 32768) throw Error("bricked volume", "is not signed");
  if (min_raw < 32768) throw Error("bricked volume", "holds negative values");
  const int64_t E = B + 1;
  for (size_t b : stored()) {
    const auto [bx, by, bz] = grid(b);
    const int64_t e[3] = {std::min(E, dims[0] - bx * B), std::min(E, dims[1] - by * B), std::min(E, dims[2] - bz * B)};
    uint16_t* d = block(b);
    for (int64_t x = 0; x < e[0]; ++x)
      for (int64_t y = 0; y < e[1]; ++y)
        for (int64_t z = 0; z < e[2]; ++z) d[(x * E + y) * E + z] = uint16_t(d[(x * E + y) * E + z] - 32768);
    block_min[b] = uint16_t(block_min[b] - 32768);
    block_max[b] = uint16_t(block_max[b] - 32768);
  }
  min_raw = uint16_t(min_raw - 32768);
  max_raw = uint16_t(max_raw - 32768);
  bias = 0;
}

Volume volume_from_bricks(const BrickedVolume& bv, const VolumeInfo& info) {
  Volume v;
  v.dims = info.dims;
  v.spacing = info.spacing;
  v.type = info.type;
  v.map = info.map;
  v.allocate("volume");
  const int64_t B = bv.B, E = B + 1;
  parallel_for_each(int64_t(0), v.dims[2], [&](int64_t z) {
    for (int64_t y = 0; y < v.dims[1]; ++y)
      for (int64_t x = 0; x < v.dims[0]; ++x) {
        // The block that owns the voxel: the last block of an axis also owns its last plane.
        const int64_t b[3] = {std::min(x / B, bv.nblocks[0] - 1), std::min(y / B, bv.nblocks[1] - 1),
                              std::min(z / B, bv.nblocks[2] - 1)};
        const uint16_t* blk = bv.block(bv.block_index(b[0], b[1], b[2]));
        v.raw[v.index(x, y, z)] = blk[((x - b[0] * B) * E + (y - b[1] * B)) * E + (z - b[2] * B)];
      }
  });
  v.update_range();
  return v;
}

}  // namespace mipcast
