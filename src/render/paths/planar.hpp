#pragma once
// The planar path (Path::Planar): any parallel cell view, each ray's segment through the block.
#include <vector>

#include "src/render/path_context.hpp"

namespace mipcast {

template <class R>
struct PlanarPath {
  using Acc = typename R::Acc;
  static constexpr Path kPath = Path::Planar;
  static constexpr bool kByColumns = false;
  const PathContext<R>& x;
  explicit PlanarPath(const PathContext<R>& ctx) : x(ctx) {}

  void cast(const BlockPlace& pl, const uint16_t* blk, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
            uint64_t& samples) const {
    const ViewSetup& view = x.view;
    const int m = view.m;
    const int64_t base_lo[2] = {pl.o[view.q[0]] << kFracBits, pl.o[view.q[1]] << kFracBits};
    Segment seg;
    seg.block = blk;
    seg.su = x.stride[view.q[0]];
    seg.sv = x.stride[view.q[1]];
    seg.sm = x.stride[m];
    seg.d[0] = view.D[0];
    seg.d[1] = view.D[1];
    x.for_each_ray(pl, bound, img, pf, [&](int c, int r, Acc& px) {
      int64_t ka = pl.k_lo, kb = pl.k_hi;
      x.q.ray_planes(c, r, pl.lo, pl.hi, ka, kb);
      if (ka > kb) return;
      for (int s = 0; s < 2; ++s) seg.p0[s] = view.pos(s, c, r, ka) - base_lo[s];
      seg.k0 = int32_t(ka - pl.o[m]);
      seg.count = int32_t(kb - ka + 1);
      samples += uint64_t(seg.count);
      R::merge(px, x.k.ray(seg));
    });
  }
};

}  // namespace mipcast
