#pragma once
// Brick files (.mipc, docs/brickfile.md): a volume bricked once and saved with its block bounds and a description,
// then mapped instead of loaded and bricked (Renderer::save_bricks, Renderer::open_bricks).
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "mipcast/export.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// Whether `path` starts with the brick file signature (false when it cannot be read).
bool is_brick_file(const std::string& path);

/// What a brick file holds besides its voxels.
struct BrickFileInfo {
  VolumeInfo volume;
  int block = 0;            // block edge
  std::string description;  // free text given when it was saved (e.g. the source and its orientation)
};

/// Maps and checks a brick file (header, layout, block bounds, every checksum) and reassembles its volume: for the
/// reference renderer, export, and comparisons. Throws Error naming the file.
Volume read_brick_file(const std::string& path, BrickFileInfo* info = nullptr,
                       const std::function<void(double)>& progress = {});

/// Writes a brick file from a volume given whole, or part by part in any order (each part bricked and written as it
/// comes, so memory stays near one part's voxels). The file is made beside `path` and completed by finish().
class BrickFileBuilder {
 public:
  /// `whole`: the whole volume's dims, spacing, type and value map (its raw range is that of the parts added);
  /// `block`: the block edge; `memory_limit` bounds each part's bricks (0: the available memory). Throws Error naming
  /// `path` (for example when its disk lacks the room).
  BrickFileBuilder(const std::string& path, const VolumeInfo& whole, int block, const std::string& description,
                   size_t memory_limit = 0);
  /// Removes the file unless finish() committed it.
  ~BrickFileBuilder();
  BrickFileBuilder(const BrickFileBuilder&) = delete;
  BrickFileBuilder& operator=(const BrickFileBuilder&) = delete;
  /// Bricks `part`, placed in the whole volume by `place` (whole_dims 0: the part is the whole volume), and writes
  /// its blocks; a part's planes start on a block boundary. The part's pages are given back as it is bricked.
  /// `progress` gets the fraction of this part done.
  void add(Volume&& part, const PartPlace& place = {}, const std::function<void(double)>& progress = {});
  /// The raw range of the parts added so far (min 65535, max 0 before the first).
  uint16_t min_raw() const;
  uint16_t max_raw() const;
  /// Writes the block tables and the header with its checksums. With `commit` the file is renamed over `path`;
  /// without, it stays at temporary_path() until the builder goes (to map it meanwhile).
  void finish(bool commit, const std::function<void(double)>& progress = {});
  std::string temporary_path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

MIPCAST_API_END
}  // namespace mipcast
