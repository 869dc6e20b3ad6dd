#pragma once
// Bricks (src/render/bricks.cpp): the volume as the engine holds it, blocks of (B + 1)^3 voxels with one voxel of
// overlap, stored contiguously, with their minima and maxima.
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/mapping_watch.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/volume.hpp"

struct stat;

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Zero-filled memory straight from the operating system: a page costs nothing until it is written.
class ZeroBuffer {
 public:
  ZeroBuffer() = default;
  explicit ZeroBuffer(size_t elems);  // throws Error when the system refuses
  ZeroBuffer(ZeroBuffer&& o) noexcept { swap(o); }
  ZeroBuffer& operator=(ZeroBuffer&& o) noexcept {
    swap(o);
    return *this;
  }
  ZeroBuffer(const ZeroBuffer&) = delete;
  ZeroBuffer& operator=(const ZeroBuffer&) = delete;
  ~ZeroBuffer();
  /// `elems` voxels of an open file from byte `offset` (a multiple of the page size), mapped read-only (with
  /// `populate`, every page at once: one call instead of a fault per page) and watched (mapping_watch.hpp) against
  /// the file's state `as_mapped`; throws Error naming `name`.
  static ZeroBuffer map_file(int fd, size_t offset, size_t elems, const std::string& name, bool populate,
                             const struct stat& as_mapped);
  uint16_t* data() { return p_; }
  const uint16_t* data() const { return p_; }
  size_t size() const { return n_; }
  bool mapped() const { return watch_ != nullptr; }  // a file's pages (map_file)
  /// The watch of a file's pages (map_file), else nullptr.
  const MappingWatch* watch() const { return watch_.get(); }

 private:
  void swap(ZeroBuffer& o) noexcept {
    std::swap(p_, o.p_);
    std::swap(n_, o.n_);
    std::swap(watch_, o.watch_);
  }
  uint16_t* p_ = nullptr;
  size_t n_ = 0;
  std::unique_ptr<MappingWatch> watch_;
};

/// Voxels to brick: a Volume's raw values, or a caller's buffer converted on the fly.
struct BrickSource {
  const void* data = nullptr;
  ScalarType type = ScalarType::U16;  // I16: raw = value + 32768
  bool raw = true;                    // data are raw values already (a Volume's)
  std::array<int64_t, 3> dims{};
  std::array<double, 3> spacing{};
  Volume* consume = nullptr;  // a volume whose pages are given back while bricking
  /// A part of a larger volume: its place (whole_dims 0: the voxels are the whole volume).
  PartPlace place;
  bool give_back = false;  // data's own pages may be given back while bricking (a read-only file mapping)
};

/// A volume's raw values as a source of bricks.
BrickSource source_of(const Volume& v);
/// A caller's buffer as a source of bricks (converted to raw values as it is bricked).
BrickSource source_of(const VolumeBuffer& buf);

/// The volume stored as contiguous blocks of (B+1)^3 voxels (one voxel of overlap), with each block's min and max.
/// Inside a block z is the fastest axis, then y, then x (z lines are contiguous: see docs/performance.md).
struct BrickedVolume {
  int B = 0;
  std::array<int64_t, 3> dims{}, nblocks{};  // of the whole volume
  std::array<int64_t, 3> first{}, count{};   // the blocks stored (all, or a part's): first .. first + count - 1
  std::array<double, 3> spacing{};
  size_t block_elems = 0;  // (B+1)^3
  ZeroBuffer data;         // the blocks; the parts of edge blocks outside the volume stay zero (and unwritten)
  std::vector<uint16_t> block_min, block_max;
  uint16_t min_raw = 0, max_raw = 0;
  int32_t bias = 0;  // raw = value + bias

  /// `progress` (optional) is called on this thread with the fraction done; `memory_limit` 0: available memory.
  static BrickedVolume build(const BrickSource& src, int B, size_t memory_limit,
                             const std::function<void(double)>& progress = {});
  static BrickedVolume build(const Volume& v, int B, const std::function<void(double)>& progress = {});
  /// Storage for all blocks of a volume of `dims`, none filled yet (min_raw 65535, max_raw 0): fill() adds parts.
  static BrickedVolume whole(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing, ScalarType type,
                             int B, size_t memory_limit);
  /// Bricks `src` (the whole volume, or a part of it whose blocks are stored here) into this storage, widening the
  /// raw range; `progress` as for build.
  void fill(const BrickSource& src, const std::function<void(double)>& progress = {});
  /// The blocks of this volume that `src` (a part of it) fills (Error "part" when off the block grid).
  std::vector<size_t> part_block_indices(const BrickSource& src) const;
  /// Stores signed bricks whose values are all >= 0 as unsigned ones (raw = value), as make_unsigned does a volume.
  void make_unsigned();
  size_t block_index(int64_t bx, int64_t by, int64_t bz) const {
    return size_t((bz * nblocks[1] + by) * nblocks[0] + bx);
  }
  /// The stored blocks' indices, in storage order.
  std::vector<size_t> stored() const;
  /// Block b's index along each axis of the block grid.
  std::array<int64_t, 3> grid(size_t b) const {
    return {int64_t(b) % nblocks[0], (int64_t(b) / nblocks[0]) % nblocks[1], int64_t(b) / (nblocks[0] * nblocks[1])};
  }
  const uint16_t* block(size_t b) const { return data.data() + slot(b) * block_elems; }
  uint16_t* block(size_t b) { return data.data() + slot(b) * block_elems; }

 private:
  static BrickedVolume allocate(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                                ScalarType type, int B, const std::array<int64_t, 3>& first,
                                const std::array<int64_t, 3>& count, size_t limit);
  size_t slot(size_t b) const {  // storage position of stored block b
    const auto [bx, by, bz] = grid(b);
    return size_t(((bz - first[2]) * count[1] + by - first[1]) * count[0] + bx - first[0]);
  }
};

/// The volume held by bricks (each voxel from the block that owns it).
Volume volume_from_bricks(const BrickedVolume& bv, const VolumeInfo& info);

/// Releases the physical pages wholly inside each [begin, end) range (their contents become zero, or the file's
/// again for a file mapping).
void release_pages(const std::vector<std::pair<const void*, const void*>>& ranges);

MIPCAST_INTERNAL_END
}  // namespace mipcast
