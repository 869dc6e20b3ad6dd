// Volume rendering on the bricks (docs/geometry.md, "Volume rendering"; docs/architecture.md). Compositing is
// ordered, so the image is cut into tiles, each tile walks the blocks its rays meet front to back and keeps its rays'
// colour and opacity between blocks; blocks whose value range has no opacity are never visited, and a ray that has
// ended costs nothing behind. Each sample is the reference's, composited with the same operations.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <functional>

#include "mipcast/error.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/engine.hpp"
#include "src/render/front_to_back.hpp"
#include "src/render/subcells.hpp"
#include "src/render/view_queries.hpp"
#include "src/render/vrt.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {

namespace {

constexpr int kTile = 32;

}  // namespace

const Subcells& Engine::subcells(int nthreads) const {
  std::call_once(vrt_derived_->once, [&] {
    vrt_derived_->data = std::make_shared<const Subcells>(make_subcells(bricks_, nthreads, block_reads()));
  });
  return *static_cast<const Subcells*>(vrt_derived_->data.get());
}

void Engine::render_vrt(const ViewSetup& view, const VrtParams& p, int threads_now, ColorImage& out,
                        RenderCounters* counters, const std::atomic<bool>* cancel) const {
  check_render(view, threads_now);
  if (!sched_.bricked) {
    out = render_vrt_reference(*plain_, view, p);
    return;
  }
  const BrickedVolume& bv = bricks_;
  // A part renders its own block layers; its gradients at their boundaries need a layer of the neighbours.
  std::array<int64_t, 3> own_lo{0, 0, 0}, own_hi{};
  for (int a = 0; a < 3; ++a) {
    const size_t x = size_t(a);
    own_lo[x] = a == own_axis_ ? own_layers_[0] : bv.first[x];
    own_hi[x] = a == own_axis_ ? own_layers_[1] : bv.first[x] + bv.count[x] - 1;
    if ((own_lo[x] > 0 && bv.first[x] > own_lo[x] - 1) ||
        (own_hi[x] < bv.nblocks[x] - 1 && bv.first[x] + bv.count[x] - 1 < own_hi[x] + 1))
      throw Error("volume",
                  "volume rendering of a part needs a block layer of its neighbours on each side, for the gradients "
                  "at its boundaries (PartOf::own)");
  }
  check_file();
  const VrtTable t = make_vrt_table(p, info_);
  const int B = bv.B;
  const ViewQueries vq(view, bv);
  const size_t nb = bv.block_min.size();

  // The blocks that may add colour, their places and keys front to back.
  const BlockOrder order(view, bv);
  const int nthreads = threads_now > 0 ? threads_now : threads();
  // Out of core, the blocks read are given back past the budget, as the projections' are (each once a frame).
  std::function<void(size_t)> read;
  if (residency_) read = [this](size_t b) { note_read(b); };
  const Subcells& sub = subcells(nthreads);
  std::unique_ptr<std::atomic<bool>[]> noted;
  if (residency_) noted = std::make_unique<std::atomic<bool>[]>(nb);
  const size_t per = size_t(sub.n) * size_t(sub.n) * size_t(sub.n);
  std::vector<BlockPlace> places(nb);
  std::vector<OrderedBlock> blocks;
  std::vector<uint8_t> opaque_sub(nb * per, 0);  // whether a sub-block has opacity, for the blocks visited
  uint64_t skipped = 0;
  for (size_t b : bv.stored()) {
    const std::array<int64_t, 3> bi = bv.grid(b);
    if (bi[0] < own_lo[0] || bi[0] > own_hi[0] || bi[1] < own_lo[1] || bi[1] > own_hi[1] || bi[2] < own_lo[2] ||
        bi[2] > own_hi[2])
      continue;  // a neighbour's (for gradients only)
    if (!t.any_opaque(bv.block_min[b], bv.block_max[b])) {
      ++skipped;
      continue;
    }
    // The box of the sub-blocks with opacity, as the lower voxel indices of its samples.
    int c0[3] = {sub.n, sub.n, sub.n}, c1[3] = {-1, -1, -1};
    for (int cx = 0; cx < sub.n; ++cx)
      for (int cy = 0; cy < sub.n; ++cy)
        for (int cz = 0; cz < sub.n; ++cz) {
          const size_t at = b * per + (size_t(cx) * size_t(sub.n) + size_t(cy)) * size_t(sub.n) + size_t(cz);
          if (!t.any_opaque(sub.lo[at], sub.hi[at])) continue;
          opaque_sub[at] = 1;
          const int c[3] = {cx, cy, cz};
          for (int a = 0; a < 3; ++a) c0[a] = std::min(c0[a], c[a]), c1[a] = std::max(c1[a], c[a]);
        }
    if (c1[0] < 0) {
      ++skipped;
      continue;
    }
    const int64_t bo[3] = {bi[0] * B, bi[1] * B, bi[2] * B};
    IndexBox floors;
    for (int a = 0; a < 3; ++a) {
      floors.lo[size_t(a)] = bo[a] + c0[a] * kSub;
      floors.hi[size_t(a)] = c1[a] == sub.n - 1 ? bo[a] + B : bo[a] + c1[a] * kSub + kSub - 1;
    }
    places[b] = vq.place(b, &floors);
    if (places[b].empty()) {
      ++skipped;
      continue;
    }
    blocks.push_back({b, order.key(bi.data())});
  }
  std::stable_sort(blocks.begin(), blocks.end(),
                   [](const OrderedBlock& x, const OrderedBlock& y) { return x.key < y.key; });

  // Which samples have opacity (a sample of none is passed over); a parallel view's rays share one step, so their
  // corrected opacities are one table.
  std::vector<float> opacity(t.rgba.size());
  for (size_t i = 0; i < opacity.size(); ++i) opacity[i] = t.rgba[i][3];
  std::vector<float> corrected;
  if (!view.perspective || view.sampling == Sampling::Trilinear) {
    const VrtRay r0 = vrt_ray(view, t, 0, 0, view.m);
    corrected.resize(t.rgba.size());
    for (size_t i = 0; i < corrected.size(); ++i) corrected[i] = corrected_opacity(t.rgba[i][3], r0.ratio);
  }

  out.width = view.width;
  out.height = view.height;
  out.rgba.assign(size_t(view.width) * size_t(view.height) * 4, 0.0f);
  const int tiles_x = (view.width + kTile - 1) / kTile, tiles_y = (view.height + kTile - 1) / kTile;
  const bool tri = view.sampling == Sampling::Trilinear;
  const int32_t E = B + 1;
  // A cell sample's sub-block along each axis from its lower voxel's local index, the sub-blocks' strides per axis.
  std::vector<int32_t> sub_of(static_cast<size_t>(E));
  for (int32_t l = 0; l < E; ++l) sub_of[size_t(l)] = std::min(l / kSub, sub.n - 1);
  const int64_t sub_stride[3] = {int64_t(sub.n) * sub.n, sub.n, 1};
  const int32_t stride[3] = {E * E, E, 1};
  auto voxel = [&](int64_t x, int64_t y, int64_t z) {
    const int64_t i[3] = {x, y, z};
    int64_t blk[3], off = 0;
    for (int a = 0; a < 3; ++a) {
      blk[a] = std::min(i[a] / B, bv.nblocks[size_t(a)] - 1);
      off += (i[a] - blk[a] * B) * stride[a];
    }
    return bv.block(bv.block_index(blk[0], blk[1], blk[2]))[off];
  };
  // Whether voxels a..b along axis `a` lie within block `pl`'s stored voxels and the volume (so that no clamping
  // applies and the block holds them).
  const auto inside = [&](const BlockPlace& pl, int a, int64_t lo, int64_t hi) {
    return lo >= pl.o[a] && hi <= std::min<int64_t>(pl.o[a] + B, bv.dims[size_t(a)] - 1);
  };
  std::atomic<uint64_t> samples_total{0}, cast_total{0};

  parallel_chunks(0, size_t(tiles_x) * size_t(tiles_y), 1, nthreads, [&](size_t lo, size_t hi) {
    std::vector<VrtPixel> px(size_t(kTile) * kTile);
    std::vector<Ray> rays(tri ? 0 : px.size());
    std::vector<TriRay> tri_rays(tri ? px.size() : 0);
    std::vector<VrtRay> vr(px.size());
    std::vector<char> fwd(px.size());
    std::vector<size_t> mine;
    uint64_t samples = 0, cast = 0;
    for (size_t tile = lo; tile < hi; ++tile) {
      if (cancel && cancel->load(std::memory_order_relaxed)) return;
      const int c0 = int(tile % size_t(tiles_x)) * kTile, r0 = int(tile / size_t(tiles_x)) * kTile;
      const int c1 = std::min(c0 + kTile, view.width) - 1, r1 = std::min(r0 + kTile, view.height) - 1;
      const int tw = c1 - c0 + 1;
      for (int r = r0; r <= r1; ++r)
        for (int c = c0; c <= c1; ++c) {
          const size_t i = size_t(r - r0) * size_t(tw) + size_t(c - c0);
          px[i] = VrtPixel();
          int m = 0;
          if (tri) {
            tri_rays[i] = view.tri_ray(c, r);
            px[i].done = tri_rays[i].empty;
          } else {
            rays[i] = view.ray(c, r);
            m = rays[i].m;
            px[i].done = rays[i].empty;
            fwd[i] = ray_direction(view, c, r)[size_t(m)] > 0;
          }
          vr[i] = vrt_ray(view, t, c, r, m);
          if (!corrected.empty()) vr[i].corrected = corrected.data();
        }
      mine.clear();
      for (const OrderedBlock& ob : blocks) {
        const BlockPlace& pl = places[ob.b];
        if (pl.c1 >= c0 && pl.c0 <= c1 && pl.r1 >= r0 && pl.r0 <= r1) mine.push_back(ob.b);
      }
      for (size_t b : mine) {
        const BlockPlace& pl = places[b];
        const uint16_t* blk = bv.block(b);
        // A sample in a sub-block without opacity has none (its value lies within the sub-block's range).
        const uint8_t* opaque = opaque_sub.data() + b * per;
        bool any = false;
        for (int r = std::max(r0, pl.r0); r <= std::min(r1, pl.r1); ++r) {
          for (int c = std::max(c0, pl.c0); c <= std::min(c1, pl.c1); ++c) {
            const size_t i = size_t(r - r0) * size_t(tw) + size_t(c - c0);
            VrtPixel& p = px[i];
            if (p.done) continue;
            if (tri) {
              const TriRay& ray = tri_rays[i];
              int64_t ja = 0, jb = ray.count - 1;
              vq.tri_ray_samples(ray, pl.plo, pl.phi, ja, jb);
              for (int64_t j = ja; j <= jb && !p.done; ++j) {
                int64_t i0[3], i1[3], l0[3], l1[3];
                float w[3];
                for (int a = 0; a < 3; ++a) {
                  const int64_t pos = ray.pos(a, j);
                  i0[a] = pos >> kFracBits;
                  i1[a] = std::min(i0[a] + 1, bv.dims[size_t(a)] - 1);
                  w[a] = weight_of(pos);
                  l0[a] = i0[a] - pl.o[a];
                  l1[a] = std::min<int64_t>(l0[a] + 1, B);  // beyond the block only at weight 0
                }
                ++samples;
                if (!opaque[sub_of[size_t(l0[0])] * sub_stride[0] + sub_of[size_t(l0[1])] * sub_stride[1] +
                            sub_of[size_t(l0[2])] * sub_stride[2]])
                  continue;  // a sub-block without opacity
                vrt_sample(
                    t, vr[i], block_trilinear(blk, l0, l1, stride, w),
                    [&](float* g) {
                      if (inside(pl, 0, i0[0] - 1, i0[0] + 2) && inside(pl, 1, i0[1] - 1, i0[1] + 2) &&
                          inside(pl, 2, i0[2] - 1, i0[2] + 2)) {
                        const auto local = [&](int64_t x, int64_t y, int64_t z) {
                          return blk[(x - pl.o[0]) * stride[0] + (y - pl.o[1]) * stride[1] + (z - pl.o[2]) * stride[2]];
                        };
                        tri_gradient(local, t, i0, i1, w, g);
                      } else {
                        tri_gradient(voxel, t, i0, i1, w, g);
                      }
                    },
                    p);
              }
              any = any || ja <= jb;
            } else {
              const Ray& ray = rays[i];
              const int m = ray.m, qu = ray.q[0], qv = ray.q[1];
              int64_t ka = pl.pk_lo[m], kb = pl.pk_hi[m];
              ViewQueries::ray_samples(ray, pl.plo, pl.phi, ka, kb);
              if (ka > kb) continue;
              any = true;
              // The samples front to back, stepping the fixed-point positions and the plane; a sample without
              // opacity is passed over after one table lookup.
              const int64_t n = kb - ka + 1, dk = fwd[i] ? 1 : -1;
              int64_t k = fwd[i] ? ka : kb, pu = ray.pos(0, k), pv = ray.pos(1, k);
              const int64_t du = dk * ray.D[0], dv = dk * ray.D[1];
              const int64_t su = stride[qu], sv = stride[qv], ou = pl.o[qu], ov = pl.o[qv];
              const uint16_t* plane = blk + (k - pl.o[m]) * stride[m];
              const int64_t dplane = dk * stride[m];
              const int64_t smu = sub_stride[qu], smv = sub_stride[qv], smm = sub_stride[m];
              int64_t taken = n;
              for (int64_t j = 0; j < n; ++j, k += dk, pu += du, pv += dv, plane += dplane) {
                const int64_t lu = (pu >> kFracBits) - ou, lv = (pv >> kFracBits) - ov;
                if (!opaque[sub_of[size_t(lu)] * smu + sub_of[size_t(lv)] * smv + sub_of[size_t(k - pl.o[m])] * smm])
                  continue;
                const uint16_t* q = plane + lu * su + lv * sv;
                const int64_t eu = lu < B ? su : 0, ev = lv < B ? sv : 0;  // beyond the block only at weight 0
                const float wu = weight_of(pu), wv = weight_of(pv);
                const uint16_t value = bilinear(q[0], q[eu], q[ev], q[eu + ev], wu, wv);
                if (!(opacity[value - t.lo] > 0.0f)) continue;
                const int64_t iu = pu >> kFracBits, iv = pv >> kFracBits;
                vrt_sample(
                    t, vr[i], value,
                    [&](float* g) {
                      const int64_t iu1 = std::min(iu + 1, bv.dims[size_t(qu)] - 1),
                                    iv1 = std::min(iv + 1, bv.dims[size_t(qv)] - 1);
                      // The stencil (one voxel around the sample's 4) within this block and the volume: read here.
                      if (inside(pl, qu, iu - 1, iu + 2) && inside(pl, qv, iv - 1, iv + 2) &&
                          inside(pl, m, k - 1, k + 1)) {
                        interior_cell_gradient(q, su, sv, stride[m], t, m, qu, qv, wu, wv, g);
                      } else {
                        cell_gradient(voxel, t, m, qu, qv, k, iu, iu1, iv, iv1, wu, wv, g);
                      }
                    },
                    p);
                if (p.done) {
                  taken = j + 1;
                  break;
                }
              }
              samples += uint64_t(taken);
            }
          }
        }
        if (any) ++cast;
        if (noted && !noted[b].exchange(true)) read(b);
      }
      for (int r = r0; r <= r1; ++r)
        for (int c = c0; c <= c1; ++c) {
          const VrtPixel& p = px[size_t(r - r0) * size_t(tw) + size_t(c - c0)];
          float* o = &out.rgba[(size_t(r) * size_t(view.width) + size_t(c)) * 4];
          o[0] = p.c[0], o[1] = p.c[1], o[2] = p.c[2], o[3] = p.a;
        }
    }
    samples_total += samples;
    cast_total += cast;
  });
  if (cancel && cancel->load()) throw CancelledError("render", "cancelled");
  check_file();
  if (counters) {
    counters->samples += samples_total.load();
    counters->blocks_cast += cast_total.load();
    counters->blocks_skipped += skipped;
  }
}

}  // namespace mipcast
