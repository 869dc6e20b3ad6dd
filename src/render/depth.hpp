#pragma once
// What the depth reference and the engine's depth pass share (docs/geometry.md, "Depth").
#include <cstdint>

#include "mipcast/depth.hpp"
#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/projection.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// A fixed-point position (kFracBits) as a continuous voxel index.
inline double fixed_to_index(int64_t pos) { return double(pos) / double(int64_t(1) << kFracBits); }

/// The continuous voxel index of a cell sample: plane k along m, fixed-point positions pu, pv along qu, qv.
inline void cell_index(int m, int qu, int qv, int64_t k, int64_t pu, int64_t pv, double* idx) {
  idx[m] = double(k);
  idx[qu] = fixed_to_index(pu);
  idx[qv] = fixed_to_index(pv);
}

/// Throws Error naming "mode" unless the mode is MIP or MinIP.
void check_depth_mode(Mode m);

MIPCAST_INTERNAL_END
}  // namespace mipcast
