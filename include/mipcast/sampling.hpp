#pragma once
// The sample definition shared by every engine: the bilinear interpolation of 4 voxels of one plane,
// computed in float with one fixed order of operations (no fused multiply-add), so that scalar and SIMD
// code produce identical bits. Any vector kernel must mirror these operations one for one.
#include <cstdint>

#include "mipcast/geometry.hpp"

namespace mipcast {

/// Interpolation weight of a fixed-point position: its top kWeightBits fractional bits, in [0, 1).
inline float weight_of(int64_t pos) {
  const uint32_t f = uint32_t(pos >> (kFracBits - kWeightBits)) & ((1u << kWeightBits) - 1u);
  return float(int32_t(f)) * (1.0f / float(1u << kWeightBits));
}

/// v00 at (u, v), v10 at (u + 1, v), v01 at (u, v + 1), v11 at (u + 1, v + 1). Raw (biased) values.
inline uint16_t bilinear(uint16_t v00, uint16_t v10, uint16_t v01, uint16_t v11, float wu, float wv) {
  const float a = float(v00) + (float(v10) - float(v00)) * wu;
  const float b = float(v01) + (float(v11) - float(v01)) * wu;
  const float s = a + (b - a) * wv;
  return uint16_t(int32_t(s + 0.5f));
}

}  // namespace mipcast
