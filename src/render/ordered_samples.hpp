#pragma once
// Each ray's samples in order, front to back, read plainly from a volume (neighbours clamped): how the references of
// the ordered renders (volume rendering, depth) walk a ray.
#include <algorithm>
#include <cstdint>

#include "mipcast/geometry.hpp"
#include "mipcast/sampling.hpp"
#include "mipcast/volume.hpp"
#include "src/render/vrt.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// A cell sample: plane k along m, fixed-point positions pu, pv along qu, qv, its four voxels' indices (the upper
/// clamped to the volume) and weights, and its value.
struct CellSample {
  int m, qu, qv;
  int64_t k, pu, pv, iu, iu1, iv, iv1;
  float wu, wv;
  uint16_t value;
};

/// Calls f(sample) for each cell sample of `ray` (pixel (c, r)), front to back, while f returns true.
template <class F>
void for_each_cell_sample(const Volume& vol, const ViewSetup& view, const Ray& ray, int c, int r, const F& f) {
  const int m = ray.m, qu = ray.q[0], qv = ray.q[1];
  const bool forward = ray_direction(view, c, r)[size_t(m)] > 0;
  for (int64_t i = 0; i < vol.dims[size_t(m)]; ++i) {
    const int64_t k = forward ? i : vol.dims[size_t(m)] - 1 - i;
    if (!ray.exists(k)) continue;
    CellSample s{m, qu, qv, k, ray.pos(0, k), ray.pos(1, k), 0, 0, 0, 0, 0, 0, 0};
    s.iu = s.pu >> kFracBits, s.iv = s.pv >> kFracBits;
    s.iu1 = std::min(s.iu + 1, vol.dims[size_t(qu)] - 1), s.iv1 = std::min(s.iv + 1, vol.dims[size_t(qv)] - 1);
    auto at = [&](int64_t a, int64_t b) {
      int64_t x[3];
      x[m] = k;
      x[qu] = a;
      x[qv] = b;
      return vol.at(x[0], x[1], x[2]);
    };
    s.wu = weight_of(s.pu), s.wv = weight_of(s.pv);
    s.value = bilinear(at(s.iu, s.iv), at(s.iu1, s.iv), at(s.iu, s.iv1), at(s.iu1, s.iv1), s.wu, s.wv);
    if (!f(s)) return;
  }
}

/// A trilinear sample: fixed-point positions, the lower and upper (clamped) voxel indices, weights and value.
struct TriSample {
  int64_t j;  // the sample's index along the ray
  int64_t pos[3], i0[3], i1[3];
  float w[3];
  uint16_t value;
};

/// Calls f(sample) for each trilinear sample of `ray`, front to back, while f returns true.
template <class F>
void for_each_tri_sample(const Volume& vol, const TriRay& ray, const F& f) {
  for (int64_t j = 0; j < ray.count; ++j) {
    if (!ray.exists(j)) continue;
    TriSample s{};
    s.j = j;
    for (int a = 0; a < 3; ++a) {
      s.pos[a] = ray.pos(a, j);
      s.i0[a] = s.pos[a] >> kFracBits;
      s.i1[a] = std::min(s.i0[a] + 1, vol.dims[size_t(a)] - 1);
      s.w[a] = weight_of(s.pos[a]);
    }
    uint16_t v[2][2][2];
    for (int x = 0; x < 2; ++x)
      for (int y = 0; y < 2; ++y)
        for (int z = 0; z < 2; ++z)
          v[x][y][z] = vol.at(x ? s.i1[0] : s.i0[0], y ? s.i1[1] : s.i0[1], z ? s.i1[2] : s.i0[2]);
    s.value = trilinear(v, s.w[0], s.w[1], s.w[2]);
    if (!f(s)) return;
  }
}

MIPCAST_INTERNAL_END
}  // namespace mipcast
