#pragma once
// Sub-blocks of the bricks with the value range of their voxels, for the renders that pass over the samples a
// sub-block cannot hold (volume rendering, the depth-enhanced projections).
#include <cstdint>
#include <functional>
#include <vector>

#include "mipcast/export.hpp"
#include "src/render/bricks.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

// Sub-blocks of kSub voxels along each axis (the last to the block's edge), with the value range of their voxels
// (one voxel of overlap, as blocks have): a view's transfer function then narrows a block to the box of its sub-blocks
// with opacity, samples outside it are not taken, and samples inside it whose lower voxel lies in a sub-block without
// opacity are passed over before they are interpolated (they have none).
constexpr int kSub = 4;
struct Subcells {
  int n = 1;                     // sub-blocks per block edge
  std::vector<uint16_t> lo, hi;  // [b * n^3 + (cx * n + cy) * n + cz]
};

/// The sub-blocks of the stored blocks of `bv` on `threads` workers; done(b) after block b (its pages read).
Subcells make_subcells(const BrickedVolume& bv, int threads, const std::function<void(size_t)>& done);

MIPCAST_INTERNAL_END
}  // namespace mipcast
