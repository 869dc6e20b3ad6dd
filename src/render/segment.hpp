#pragma once
// Internal: one ray through one block, the unit of work of the sampling kernels.
#include <cstdint>
#include <string>

namespace mipcast {

/// Samples j = 0 .. count-1 lie on block-local plane k0 + j at the local fixed-point in-plane positions
/// p0[s] + j * d[s] (kFracBits fractional bits, always within the block's stored voxels).
struct Segment {
  const uint16_t* block;
  int64_t p0[2];
  int64_t d[2];
  int32_t k0, count;
  int32_t su, sv, sm;  // element strides of the in-plane axes and of the plane axis
};

/// The max sample of a segment (0 if count == 0): plain scalar loop.
uint16_t cast_scalar(const Segment& s);
/// The same with the SIMD kernel of the dispatched target.
uint16_t cast_simd(const Segment& s);
/// The target cast_simd runs on.
std::string simd_target_name();

}  // namespace mipcast
