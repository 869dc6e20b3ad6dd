#pragma once
// The order in which rays meet blocks, for the renders whose samples are taken in order along each ray (volume
// rendering, depth): a key per block that grows strictly from one block of a ray to the next. Along each axis a
// ray's blocks run one way: for a parallel view the direction's sign; for a perspective one away from the eye's
// block. The key sums each axis' rank.
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>

#include "mipcast/geometry.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/bricks.hpp"

namespace mipcast {

struct OrderedBlock {
  size_t b;
  int64_t key;
};

class BlockOrder {
 public:
  BlockOrder(const ViewSetup& view, const BrickedVolume& bv) : view_(view), nblocks_(bv.nblocks) {
    for (int a = 0; a < 3; ++a)
      eye_block_[size_t(a)] =
          int64_t(std::floor((view.eye[size_t(a)] + view.C[size_t(a)]) / view.spacing[size_t(a)] / bv.B));
  }
  /// The key of the block of grid index bi.
  int64_t key(const int64_t* bi) const {
    int64_t key = 0;
    for (int a = 0; a < 3; ++a) {
      if (view_.perspective)
        key += std::abs(bi[a] - eye_block_[size_t(a)]);
      else
        key += view_.cam.f[size_t(a)] >= 0 ? bi[a] : nblocks_[size_t(a)] - 1 - bi[a];
    }
    return key;
  }

 private:
  const ViewSetup& view_;
  std::array<int64_t, 3> nblocks_, eye_block_{0, 0, 0};
};

/// A trilinear sample from one block: l0 and l1 the local indices of its lower and upper voxels along each axis,
/// strides per axis, weights w (trilinear()'s order).
template <class S>
inline uint16_t block_trilinear(const uint16_t* blk, const int64_t* l0, const int64_t* l1, const S* stride,
                                const float* w) {
  uint16_t v[2][2][2];
  for (int x = 0; x < 2; ++x)
    for (int y = 0; y < 2; ++y)
      for (int z = 0; z < 2; ++z)
        v[x][y][z] =
            blk[(x ? l1[0] : l0[0]) * stride[0] + (y ? l1[1] : l0[1]) * stride[1] + (z ? l1[2] : l0[2]) * stride[2]];
  return trilinear(v, w[0], w[1], w[2]);
}

}  // namespace mipcast
