// The depth pass on the bricks (docs/geometry.md, "Depth"): given a view's MIP or MinIP image, each ray walks its
// blocks front to back in tiles, as volume rendering does, and ends at its first sample equal to its pixel; a block
// whose range cannot hold the pixel's value is passed over.
#include <algorithm>
#include <limits>

#include "mipcast/error.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/depth.hpp"
#include "src/render/engine.hpp"
#include "src/render/front_to_back.hpp"
#include "src/render/view_queries.hpp"
#include "src/render/vrt.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {

namespace {
constexpr int kTile = 32;
}  // namespace

void Engine::render_depth(const ViewSetup& view, const uint16_t* image, int threads_now, float* out,
                          const std::atomic<bool>* cancel) const {
  check_render(view, threads_now);
  check_projection_part();
  check_depth_mode(view.mode);
  const size_t npix = size_t(view.width) * size_t(view.height);
  if (!sched_.bricked) {
    const DepthImage d = render_depth_reference(*plain_, view);
    std::copy(d.mm.begin(), d.mm.end(), out);
    return;
  }
  check_file();
  const bool max = view.mode == Mode::Mip;
  const BrickedVolume& bv = bricks_;
  const int B = bv.B;
  const ViewQueries vq(view, bv);
  const BlockOrder order(view, bv);
  std::vector<BlockPlace> places(bv.block_min.size());
  std::vector<OrderedBlock> blocks;
  for (size_t b : bv.stored()) {
    places[b] = vq.place(b);
    if (places[b].empty()) continue;
    blocks.push_back({b, order.key(bv.grid(b).data())});
  }
  std::stable_sort(blocks.begin(), blocks.end(),
                   [](const OrderedBlock& x, const OrderedBlock& y) { return x.key < y.key; });
  std::fill(out, out + npix, std::numeric_limits<float>::quiet_NaN());
  const bool tri = view.sampling == Sampling::Trilinear;
  const int32_t E = B + 1;
  const int64_t stride[3] = {int64_t(E) * E, E, 1};
  const int tiles_x = (view.width + kTile - 1) / kTile, tiles_y = (view.height + kTile - 1) / kTile;
  const int nthreads = threads_now > 0 ? threads_now : threads();
  parallel_chunks(0, size_t(tiles_x) * size_t(tiles_y), 1, nthreads, [&](size_t lo, size_t hi) {
    std::vector<char> done(size_t(kTile) * kTile);
    std::vector<Ray> rays(tri ? 0 : done.size());
    std::vector<TriRay> tri_rays(tri ? done.size() : 0);
    std::vector<char> fwd(done.size());
    for (size_t tile = lo; tile < hi; ++tile) {
      if (cancel && cancel->load(std::memory_order_relaxed)) return;
      const int c0 = int(tile % size_t(tiles_x)) * kTile, r0 = int(tile / size_t(tiles_x)) * kTile;
      const int c1 = std::min(c0 + kTile, view.width) - 1, r1 = std::min(r0 + kTile, view.height) - 1;
      const int tw = c1 - c0 + 1;
      // The tile's least demanding pixel: a block that cannot hold it holds none of the tile's.
      uint16_t easiest = max ? 65535 : 0;
      for (int r = r0; r <= r1; ++r)
        for (int c = c0; c <= c1; ++c) {
          const size_t i = size_t(r - r0) * size_t(tw) + size_t(c - c0);
          const uint16_t want = image[size_t(r) * size_t(view.width) + size_t(c)];
          easiest = max ? std::min(easiest, want) : std::max(easiest, want);
          if (tri) {
            tri_rays[i] = view.tri_ray(c, r);
            done[i] = tri_rays[i].empty;
          } else {
            rays[i] = view.ray(c, r);
            done[i] = rays[i].empty;
            fwd[i] = ray_direction(view, c, r)[size_t(rays[i].m)] > 0;
          }
        }
      for (const OrderedBlock& ob : blocks) {
        const BlockPlace& pl = places[ob.b];
        if (pl.c1 < c0 || pl.c0 > c1 || pl.r1 < r0 || pl.r0 > r1) continue;
        const uint16_t bmin = bv.block_min[ob.b], bmax = bv.block_max[ob.b];
        if (max ? bmax < easiest : bmin > easiest) continue;
        const uint16_t* blk = bv.block(ob.b);
        for (int r = std::max(r0, pl.r0); r <= std::min(r1, pl.r1); ++r)
          for (int c = std::max(c0, pl.c0); c <= std::min(c1, pl.c1); ++c) {
            const size_t i = size_t(r - r0) * size_t(tw) + size_t(c - c0);
            const uint16_t want = image[size_t(r) * size_t(view.width) + size_t(c)];
            if (done[i] || want < bmin || want > bmax) continue;
            float& d = out[size_t(r) * size_t(view.width) + size_t(c)];
            if (tri) {
              const TriRay& ray = tri_rays[i];
              int64_t ja = 0, jb = ray.count - 1;
              vq.tri_ray_samples(ray, pl.plo, pl.phi, ja, jb);
              for (int64_t j = ja; j <= jb; ++j) {
                int64_t l0[3], l1[3];
                float w[3];
                double at[3];
                for (int a = 0; a < 3; ++a) {
                  const int64_t pos = ray.pos(a, j);
                  l0[a] = (pos >> kFracBits) - pl.o[a];
                  l1[a] = std::min<int64_t>(l0[a] + 1, B);  // beyond the block only at weight 0
                  w[a] = weight_of(pos);
                  at[a] = fixed_to_index(pos);
                }
                if (block_trilinear(blk, l0, l1, stride, w) == want) {
                  d = float(viewer_distance(view, at));
                  done[i] = 1;
                  break;
                }
              }
            } else {
              const Ray& ray = rays[i];
              const int m = ray.m, qu = ray.q[0], qv = ray.q[1];
              int64_t ka = pl.pk_lo[m], kb = pl.pk_hi[m];
              ViewQueries::ray_samples(ray, pl.plo, pl.phi, ka, kb);
              const int64_t dk = fwd[i] ? 1 : -1;
              for (int64_t n = kb - ka + 1, k = fwd[i] ? ka : kb; n > 0; --n, k += dk) {
                const int64_t pu = ray.pos(0, k), pv = ray.pos(1, k);
                const int64_t lu = (pu >> kFracBits) - pl.o[qu], lv = (pv >> kFracBits) - pl.o[qv];
                const uint16_t* q = blk + (k - pl.o[m]) * stride[m] + lu * stride[qu] + lv * stride[qv];
                const int64_t eu = lu < B ? stride[qu] : 0, ev = lv < B ? stride[qv] : 0;  // beyond: weight 0
                if (bilinear(q[0], q[eu], q[ev], q[eu + ev], weight_of(pu), weight_of(pv)) == want) {
                  double at[3];
                  cell_index(m, qu, qv, k, pu, pv, at);
                  d = float(viewer_distance(view, at));
                  done[i] = 1;
                  break;
                }
              }
            }
          }
      }
    }
  });
  if (cancel && cancel->load()) throw CancelledError("render", "cancelled");
  check_file();
}

}  // namespace mipcast
