#pragma once
// Brick files (.mipc, docs/brickfile.md): a volume bricked once and saved with its block bounds and a description,
// then mapped instead of loaded and bricked (Renderer::save_bricks, Renderer::open_bricks).
#include <functional>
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

MIPCAST_API_END
}  // namespace mipcast
