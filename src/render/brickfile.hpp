#pragma once
// Internal: reading and writing brick files (.mipc, docs/brickfile.md).
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "mipcast/brickfile.hpp"
#include "mipcast/export.hpp"
#include "mipcast/volume.hpp"
#include "src/render/engine.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// A brick file mapped into memory: the bricked volume (its voxels the file's pages), its description.
struct BrickFile {
  BrickedVolume bricks;
  VolumeInfo info;
  std::string description;
};

/// Writes a brick file block by block, in any order (through a temporary file beside `path`; the file has its
/// whole length from the start, so blocks never written read as zeros).
class BrickFileWriter {
 public:
  /// info: the whole volume's dims, spacing, type, map and raw range (the range may be set at finish).
  BrickFileWriter(const std::string& path, const VolumeInfo& info, int block, const std::string& description);
  ~BrickFileWriter();  // removes the temporary file unless committed
  BrickFileWriter(const BrickFileWriter&) = delete;
  BrickFileWriter& operator=(const BrickFileWriter&) = delete;
  /// Block b's (B+1)^3 voxels (z fastest, then y, then x).
  void write_block(size_t b, const uint16_t* voxels);
  /// The raw range of the whole volume, known once every block is written.
  void set_range(uint16_t min_raw, uint16_t max_raw);
  /// Writes the tables and the header with its checksums (of `data`, the file's voxel data in memory, or else of
  /// the file read back); with `commit`, renames the file over `path`.
  void finish(const std::vector<uint16_t>& block_min, const std::vector<uint16_t>& block_max,
              const std::function<void(double)>& progress, const uint16_t* data, bool commit);
  /// The temporary file (to map before the writer goes, when not committed).
  std::string temporary_path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Writes a whole volume's bricks atomically; `progress` gets the fraction done.
void write_brick_file(const std::string& path, const BrickedVolume& bv, const VolumeInfo& info,
                      const std::string& description, const std::function<void(double)>& progress = {});
/// Maps and checks a brick file (header, layout, block bounds and every checksum); throws Error naming the file.
/// `memory_limit` (0: the available memory): the file's pages come in at once when it fits in half of it, else as the
/// renderer touches them.
BrickFile open_brick_file(const std::string& path, const std::function<void(double)>& progress = {},
                          size_t memory_limit = 0);

MIPCAST_INTERNAL_END
}  // namespace mipcast
