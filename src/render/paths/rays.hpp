#pragma once
// The rays path (Path::Rays): every cell view, perspective ones included; each pixel's own ray (its principal axis,
// positions, slab and eye constraint) through the block.
#include <vector>

#include "src/render/path_context.hpp"

namespace mipcast {

template <class R>
struct RaysPath {
  using Acc = typename R::Acc;
  static constexpr Path kPath = Path::Rays;
  static constexpr bool kByColumns = false;
  const PathContext<R>& x;
  explicit RaysPath(const PathContext<R>& ctx) : x(ctx) {}

  void cast(const BlockPlace& pl, const uint16_t* blk, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
            uint64_t& samples) const {
    Segment seg;
    seg.block = blk;
    x.for_each_ray(pl, bound, img, pf, [&](int c, int r, Acc& px) {
      const Ray ray = x.view.ray(c, r);
      if (ray.empty) return;
      const int m = ray.m;
      int64_t ka = pl.pk_lo[m], kb = pl.pk_hi[m];
      ViewQueries::ray_samples(ray, pl.plo, pl.phi, ka, kb);
      if (ka > kb) return;
      seg.su = x.stride[ray.q[0]];
      seg.sv = x.stride[ray.q[1]];
      seg.sm = x.stride[m];
      for (int s = 0; s < 2; ++s) {
        seg.d[s] = ray.D[s];
        seg.p0[s] = ray.pos(s, ka) - (pl.o[ray.q[s]] << kFracBits);
      }
      seg.k0 = int32_t(ka - pl.o[m]);
      seg.count = int32_t(kb - ka + 1);
      samples += uint64_t(seg.count);
      R::merge(px, x.k.ray(seg));
    });
  }
};

}  // namespace mipcast
