#pragma once
// The sample definitions shared by every engine: the bilinear interpolation of 4 voxels of one plane (cell-border
// sampling) and the trilinear interpolation of 8 voxels (trilinear sampling),
// computed in float with one fixed order of operations (no fused multiply-add), so that scalar and SIMD
// code produce identical bits. Any vector kernel must mirror these operations one for one.
#include <cstdint>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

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

/// Trilinear sampling: v[x][y][z] are the 8 voxels of the cell (0: the lower index, 1: the upper), wx, wy, wz the
/// weights along x, y and z. Interpolated along x first, then y, then z.
inline uint16_t trilinear(const uint16_t (&v)[2][2][2], float wx, float wy, float wz) {
  float c[2][2];  // [y][z]
  for (int y = 0; y < 2; ++y)
    for (int z = 0; z < 2; ++z) c[y][z] = float(v[0][y][z]) + (float(v[1][y][z]) - float(v[0][y][z])) * wx;
  const float d0 = c[0][0] + (c[1][0] - c[0][0]) * wy;
  const float d1 = c[0][1] + (c[1][1] - c[0][1]) * wy;
  const float s = d0 + (d1 - d0) * wz;
  return uint16_t(int32_t(s + 0.5f));
}

MIPCAST_API_END
}  // namespace mipcast
