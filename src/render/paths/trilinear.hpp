#pragma once
// The trilinear path (Path::Trilinear): every trilinear view; each ray's samples inside the block's cells (and the
// slab), for every camera.
#include <algorithm>
#include <vector>

#include "src/render/path_context.hpp"

namespace mipcast {

template <class R>
struct TrilinearPath {
  using Acc = typename R::Acc;
  static constexpr Path kPath = Path::Trilinear;
  static constexpr bool kByColumns = false;
  const PathContext<R>& x;
  explicit TrilinearPath(const PathContext<R>& ctx) : x(ctx) {}

  void cast(const BlockPlace& pl, const uint16_t* blk, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
            uint64_t& samples) const {
    TriSegment seg;
    seg.block = blk;
    seg.sx = x.stride[0];
    seg.sy = x.stride[1];
    x.for_each_ray(pl, bound, img, pf, [&](int c, int r, Acc& px) {
      const TriRay ray = x.view.tri_ray(c, r);
      if (ray.empty) return;
      int64_t ja = 0, jb = ray.count - 1;
      x.q.tri_ray_samples(ray, pl.plo, pl.phi, ja, jb);
      // The SIMD sums stay exact in 32 bits for up to 65536 samples: longer runs go in pieces.
      for (int64_t j = ja; j <= jb; j += 65536) {
        for (int a = 0; a < 3; ++a) {
          seg.d[a] = ray.D[a];
          seg.p0[a] = ray.pos(a, j) - (pl.o[a] << kFracBits);
        }
        seg.count = std::min<int64_t>(jb - j + 1, 65536);
        samples += uint64_t(seg.count);
        R::merge(px, x.k.tri(seg));
      }
    });
  }
};

}  // namespace mipcast
