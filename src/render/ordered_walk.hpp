#pragma once
// Each ray's samples in order, front to back, for the renders whose result depends on the order (depth, the
// depth-enhanced projections): a ray operator, defined once, takes them from the reference's plain walk of a ray and
// from the engine's walk of the blocks, so both give the same bits.
//
// A ray operator R has
//   bool take(const OrderedSample& s);               // false once the ray needs no further sample
//   bool passes(const WalkBlock& b) const;           // the block's samples cannot change the ray (it is passed over)
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <functional>
#include <limits>
#include <vector>

#include "mipcast/error.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/bricks.hpp"
#include "src/render/depth.hpp"
#include "src/render/front_to_back.hpp"
#include "src/render/ordered_samples.hpp"
#include "src/render/subcells.hpp"
#include "src/render/view_queries.hpp"
#include "src/render/vrt.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// One sample of a ray: its value, its place in the ray's order (consecutive samples differ by one) and where it
/// lies.
struct OrderedSample {
  uint16_t value = 0;
  int64_t seq = 0;
  bool tri = false;
  int m = 0, qu = 0, qv = 0;
  int64_t k = 0, pu = 0, pv = 0;  // cell samples
  int64_t pos[3] = {0, 0, 0};     // trilinear samples
  /// The continuous voxel index (x, y, z) of the sample.
  void index(double* at) const {
    if (tri)
      for (int a = 0; a < 3; ++a) at[a] = fixed_to_index(pos[a]);
    else
      cell_index(m, qu, qv, k, pu, pv, at);
  }
  double distance(const ViewerDistance& d) const {
    double at[3];
    index(at);
    return d(at);
  }
};

/// What a ray operator may ask of a block before its samples are taken: its value range and the smallest distance
/// from the viewer of any point of it (a bound; mm).
struct WalkBlock {
  uint16_t min = 0, max = 0;
  double near = 0;
};

/// The reference's walk: pixel (c, r)'s samples of `vol`, front to back, into `ray` while it takes them.
template <class R>
void walk_ray(const Volume& vol, const ViewSetup& view, int c, int r, R& ray) {
  if (view.sampling == Sampling::Trilinear) {
    for_each_tri_sample(vol, view.tri_ray(c, r), [&](const TriSample& s) {
      OrderedSample o;
      o.value = s.value;
      o.tri = true;
      o.seq = s.j;
      for (int a = 0; a < 3; ++a) o.pos[a] = s.pos[a];
      return ray.take(o);
    });
  } else {
    const Ray cr = view.ray(c, r);
    const bool fwd = ray_direction(view, c, r)[size_t(cr.m)] > 0;
    for_each_cell_sample(vol, view, cr, c, r, [&](const CellSample& s) {
      OrderedSample o;
      o.value = s.value;
      o.seq = fwd ? s.k : -s.k;
      o.m = s.m, o.qu = s.qu, o.qv = s.qv, o.k = s.k, o.pu = s.pu, o.pv = s.pv;
      return ray.take(o);
    });
  }
}

/// The smallest distance from the viewer of any point of the box lo..hi of continuous voxel indices, less a margin
/// that covers rounding.
inline double nearest_distance(const ViewSetup& view, const double* lo, const double* hi) {
  double best = std::numeric_limits<double>::infinity();
  if (view.perspective) {
    // The box's point nearest the eye.
    double at[3];
    for (int a = 0; a < 3; ++a) {
      const double e = (view.eye[size_t(a)] + view.C[size_t(a)]) / view.spacing[size_t(a)];
      at[a] = std::clamp(e, lo[a], hi[a]);
    }
    best = viewer_distance(view, at);
  } else {
    for (int corner = 0; corner < 8; ++corner) {
      double at[3];
      for (int a = 0; a < 3; ++a) at[a] = (corner >> a) & 1 ? hi[a] : lo[a];
      best = std::min(best, viewer_distance(view, at));
    }
  }
  return best - 1e-3;
}

struct WalkCounts {
  std::atomic<uint64_t> samples{0}, blocks_cast{0}, blocks_skipped{0};
};

/// The engine's walk: the image in tiles, each tile's rays through the blocks they meet front to back (BlockOrder).
/// start(c, r, ray) sets up pixel (c, r)'s operator and returns whether it needs samples; finish(c, r, ray) takes
/// its result once the blocks are walked. `read(b)` is told of each block read (out of core), when set. A sample
/// whose lower voxel lies in a sub-block of `sub` that the ray passes over (its value range as the block's) is not
/// taken: the ray sees a gap in its samples' order.
template <class R, class Start, class Finish>
void walk_blocks(const ViewSetup& view, const BrickedVolume& bv, const Subcells& sub, int nthreads,
                 const std::atomic<bool>* cancel, const std::function<void(size_t)>& read, WalkCounts& counts,
                 const Start& start, const Finish& finish) {
  constexpr int kTile = 32;
  const int B = bv.B;
  const ViewQueries vq(view, bv);
  const BlockOrder order(view, bv);
  std::vector<BlockPlace> places(bv.block_min.size());
  std::vector<OrderedBlock> blocks;
  std::vector<WalkBlock> info(bv.block_min.size());
  for (size_t b : bv.stored()) {
    places[b] = vq.place(b);
    if (places[b].empty()) continue;
    const std::array<int64_t, 3> bi = bv.grid(b);
    blocks.push_back({b, order.key(bi.data())});
    double lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = double(bi[size_t(a)] * B);
      hi[a] = double(std::min<int64_t>(bi[size_t(a)] * B + B, bv.dims[size_t(a)] - 1));
    }
    info[b] = {bv.block_min[b], bv.block_max[b], nearest_distance(view, lo, hi)};
  }
  std::stable_sort(blocks.begin(), blocks.end(),
                   [](const OrderedBlock& x, const OrderedBlock& y) { return x.key < y.key; });
  const bool tri = view.sampling == Sampling::Trilinear;
  const int32_t E = B + 1;
  const int64_t stride[3] = {int64_t(E) * E, E, 1};
  const int tiles_x = (view.width + kTile - 1) / kTile, tiles_y = (view.height + kTile - 1) / kTile;
  std::vector<int32_t> sub_of(static_cast<size_t>(E));  // a local voxel index's sub-block
  for (int32_t l = 0; l < E; ++l) sub_of[size_t(l)] = std::min(l / kSub, sub.n - 1);
  const int64_t sub_stride[3] = {int64_t(sub.n) * sub.n, sub.n, 1};
  const size_t per = size_t(sub.n) * size_t(sub.n) * size_t(sub.n);
  parallel_chunks(0, size_t(tiles_x) * size_t(tiles_y), 1, nthreads, [&](size_t lo, size_t hi) {
    const size_t n = size_t(kTile) * kTile;
    std::vector<R> ops(n);
    std::vector<char> done(n), fwd(n);
    std::vector<Ray> rays(tri ? 0 : n);
    std::vector<TriRay> tri_rays(tri ? n : 0);
    uint64_t samples = 0, cast = 0, skipped = 0;
    for (size_t tile = lo; tile < hi; ++tile) {
      if (cancel && cancel->load(std::memory_order_relaxed)) return;
      const int c0 = int(tile % size_t(tiles_x)) * kTile, r0 = int(tile / size_t(tiles_x)) * kTile;
      const int c1 = std::min(c0 + kTile, view.width) - 1, r1 = std::min(r0 + kTile, view.height) - 1;
      const int tw = c1 - c0 + 1;
      size_t open = 0;
      for (int r = r0; r <= r1; ++r)
        for (int c = c0; c <= c1; ++c) {
          const size_t i = size_t(r - r0) * size_t(tw) + size_t(c - c0);
          ops[i] = R{};
          bool empty;
          if (tri) {
            tri_rays[i] = view.tri_ray(c, r);
            empty = tri_rays[i].empty;
          } else {
            rays[i] = view.ray(c, r);
            empty = rays[i].empty;
            fwd[i] = !empty && ray_direction(view, c, r)[size_t(rays[i].m)] > 0;
          }
          done[i] = !start(c, r, ops[i]) || empty;
          open += !done[i];
        }
      for (const OrderedBlock& ob : blocks) {
        if (open == 0) break;
        const BlockPlace& pl = places[ob.b];
        if (pl.c1 < c0 || pl.c0 > c1 || pl.r1 < r0 || pl.r0 > r1) continue;
        const WalkBlock& wb = info[ob.b];
        const uint16_t* blk = nullptr;
        const uint16_t* sub_lo = sub.lo.data() + ob.b * per;
        const uint16_t* sub_hi = sub.hi.data() + ob.b * per;
        // Whether the ray passes over the sub-block of local lower voxel (l0, l1, l2), asked again only when the ray
        // enters another sub-block (a sub-block it passes over it passes over to its end: nothing it takes there
        // changes it; one it does not might be passed later, which only costs samples).
        int64_t last_at = -1;
        bool last_passed = false;
        auto passed = [&](const R& op, int64_t l0, int64_t l1, int64_t l2) {
          const int64_t at = sub_of[size_t(l0)] * sub_stride[0] + sub_of[size_t(l1)] * sub_stride[1] +
                             sub_of[size_t(l2)] * sub_stride[2];
          if (at != last_at) {
            last_at = at;
            last_passed = op.passes(WalkBlock{sub_lo[at], sub_hi[at], wb.near});
          }
          return last_passed;
        };
        for (int r = std::max(r0, pl.r0); r <= std::min(r1, pl.r1); ++r)
          for (int c = std::max(c0, pl.c0); c <= std::min(c1, pl.c1); ++c) {
            const size_t i = size_t(r - r0) * size_t(tw) + size_t(c - c0);
            R& op = ops[i];
            if (done[i] || op.passes(wb)) continue;
            if (!blk) {
              blk = bv.block(ob.b);
              if (read) read(ob.b);
            }
            bool more = true;
            last_at = -1;
            if (tri) {
              const TriRay& ray = tri_rays[i];
              int64_t ja = 0, jb = ray.count - 1;
              vq.tri_ray_samples(ray, pl.plo, pl.phi, ja, jb);
              OrderedSample s;
              s.tri = true;
              for (int64_t j = ja; j <= jb && more; ++j) {
                int64_t l0[3], l1[3];
                float w[3];
                for (int a = 0; a < 3; ++a) {
                  s.pos[a] = ray.pos(a, j);
                  l0[a] = (s.pos[a] >> kFracBits) - pl.o[a];
                }
                if (passed(op, l0[0], l0[1], l0[2])) continue;
                for (int a = 0; a < 3; ++a) {
                  l1[a] = std::min<int64_t>(l0[a] + 1, B);  // beyond the block only at weight 0
                  w[a] = weight_of(s.pos[a]);
                }
                s.value = block_trilinear(blk, l0, l1, stride, w);
                s.seq = j;
                ++samples;
                more = op.take(s);
              }
            } else {
              const Ray& ray = rays[i];
              const int m = ray.m, qu = ray.q[0], qv = ray.q[1];
              int64_t ka = pl.pk_lo[m], kb = pl.pk_hi[m];
              ViewQueries::ray_samples(ray, pl.plo, pl.phi, ka, kb);
              const int64_t dk = fwd[i] ? 1 : -1;
              OrderedSample s;
              s.m = m, s.qu = qu, s.qv = qv;
              for (int64_t left = kb - ka + 1, k = fwd[i] ? ka : kb; left > 0 && more; --left, k += dk) {
                const int64_t pu = ray.pos(0, k), pv = ray.pos(1, k);
                const int64_t lu = (pu >> kFracBits) - pl.o[qu], lv = (pv >> kFracBits) - pl.o[qv];
                int64_t l[3];
                l[m] = k - pl.o[m], l[qu] = lu, l[qv] = lv;
                if (passed(op, l[0], l[1], l[2])) continue;
                const uint16_t* q = blk + (k - pl.o[m]) * stride[m] + lu * stride[qu] + lv * stride[qv];
                const int64_t eu = lu < B ? stride[qu] : 0, ev = lv < B ? stride[qv] : 0;  // beyond: weight 0
                s.value = bilinear(q[0], q[eu], q[ev], q[eu + ev], weight_of(pu), weight_of(pv));
                s.k = k, s.pu = pu, s.pv = pv, s.seq = fwd[i] ? k : -k;
                ++samples;
                more = op.take(s);
              }
            }
            if (!more) {
              done[i] = 1;
              --open;
            }
          }
        if (blk)
          ++cast;
        else
          ++skipped;
      }
      for (int r = r0; r <= r1; ++r)
        for (int c = c0; c <= c1; ++c) finish(c, r, ops[size_t(r - r0) * size_t(tw) + size_t(c - c0)]);
    }
    counts.samples += samples;
    counts.blocks_cast += cast;
    counts.blocks_skipped += skipped;
  });
  if (cancel && cancel->load()) throw CancelledError("render", "cancelled");
}

MIPCAST_INTERNAL_END
}  // namespace mipcast
