#pragma once
// Internal: reading and writing brick files (.mipc, docs/brickfile.md).
#include <functional>
#include <string>

#include "mipcast/brickfile.hpp"
#include "mipcast/volume.hpp"
#include "src/render/engine.hpp"

namespace mipcast {

/// A brick file mapped into memory: the bricked volume (its voxels the file's pages), its description.
struct BrickFile {
  BrickedVolume bricks;
  VolumeInfo info;
  std::string description;
};

/// Writes a whole volume's bricks atomically; `progress` gets the fraction done.
void write_brick_file(const std::string& path, const BrickedVolume& bv, const VolumeInfo& info,
                      const std::string& description, const std::function<void(double)>& progress = {});
/// Maps and checks a brick file (header, layout, block bounds and every checksum); throws Error naming the file.
BrickFile open_brick_file(const std::string& path, const std::function<void(double)>& progress = {});

}  // namespace mipcast
