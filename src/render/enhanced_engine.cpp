// The depth-enhanced projections on the bricks (docs/geometry.md, "Depth-enhanced projections"): each ray's operator
// of enhanced.hpp walks the blocks front to back in tiles (ordered_walk.hpp), passing over the blocks that cannot
// change it (docs/architecture.md states which for each).
#include <algorithm>
#include <cmath>

#include "mipcast/error.hpp"
#include "src/render/engine.hpp"
#include "src/render/enhanced.hpp"
#include "src/render/subcells.hpp"

namespace mipcast {

void Engine::check_whole(const char* what) const {
  for (int a = 0; a < 3; ++a)
    if (bricks_.count[size_t(a)] != bricks_.nblocks[size_t(a)])
      throw Error("part", std::string(what) + " renders whole volumes only (its rays depend on their order)");
}

std::function<void(size_t)> Engine::block_reads() const {
  if (!residency_) return {};
  return [this](size_t b) { note_read(b); };
}

template <class R, class Start, class Finish>
void Engine::walk(const ViewSetup& view, int threads_now, RenderCounters* counters, const std::atomic<bool>* cancel,
                  const Start& start, const Finish& finish) const {
  const int n = threads_now > 0 ? threads_now : threads();
  WalkCounts counts;
  walk_blocks<R>(view, bricks_, subcells(n), n, cancel, block_reads(), counts, start, finish);
  check_file();
  if (counters) {
    counters->samples += counts.samples;
    counters->blocks_cast += counts.blocks_cast;
    counters->blocks_skipped += counts.blocks_skipped;
  }
}

void Engine::render_dmip(const ViewSetup& view, const DmipParams& p, int threads_now, Image& out, DepthImage* depth,
                         RenderCounters* counters, const std::atomic<bool>* cancel) const {
  check_render(view, threads_now);
  check_mip_view(view, "dmip");
  check_dmip_params(p);
  if (!sched_.bricked) {
    out = render_dmip_reference(*plain_, view, p, depth);
    return;
  }
  check_whole("dmip");
  check_file();
  DmipContext x(view);
  x.strength = p.strength;
  x.base = info_.min_raw;
  out = Image{};
  out.width = view.width, out.height = view.height, out.type = info_.type, out.map = info_.map;
  out.raw.assign(size_t(view.width) * size_t(view.height), info_.min_raw);
  if (depth) *depth = DepthImage{view.width, view.height, std::vector<float>(out.raw.size(), NAN)};
  // Each pixel is at least its MIP sample weighted as the farthest sample is (w >= 1 - strength): blocks and samples
  // below that cannot give it.
  std::vector<uint16_t> mip(out.raw.size());
  render_into(view, threads_now, mip.data(), counters, cancel);
  const double farthest = 1.0 - p.strength * 1.0;
  walk<DmipRay>(
      view, threads_now, counters, cancel,
      [&](int c, int r, DmipRay& ray) {
        ray.ctx = &x;
        const uint16_t m = mip[size_t(r) * size_t(view.width) + size_t(c)];
        ray.floor = m > x.base ? x.weighted(m, farthest) : 0;
        ray.top = m;
        return true;
      },
      [&](int c, int r, const DmipRay& ray) {
        if (!ray.any) return;
        const size_t i = size_t(r) * size_t(view.width) + size_t(c);
        out.raw[i] = ray.best;
        if (depth) depth->mm[i] = float(ray.depth);
      });
}

void Engine::render_lmip(const ViewSetup& view, const LmipParams& p, int threads_now, Image& out, DepthImage* depth,
                         RenderCounters* counters, const std::atomic<bool>* cancel) const {
  check_render(view, threads_now);
  check_mip_view(view, "lmip");
  LmipContext x;
  x.threshold = lmip_raw_threshold(p, info_);
  const ViewerDistance distance(view);
  if (!sched_.bricked) {
    out = render_lmip_reference(*plain_, view, p, depth);
    return;
  }
  check_whole("lmip");
  // A ray whose maximum stays below the threshold is its MIP pixel; the others climb from their first sample at or
  // above it, and no block whose values all lie below it holds such a sample or continues a climb.
  out = Image{};
  out.width = view.width, out.height = view.height, out.type = info_.type, out.map = info_.map;
  out.raw.resize(size_t(view.width) * size_t(view.height));
  render_into(view, threads_now, out.raw.data(), counters, cancel);
  if (depth) {
    *depth = DepthImage{view.width, view.height, std::vector<float>(out.raw.size())};
    render_depth(view, out.raw.data(), threads_now, depth->mm.data(), cancel);
  }
  walk<LmipRay>(
      view, threads_now, counters, cancel,
      [&](int c, int r, LmipRay& ray) {
        ray.ctx = &x;
        return int32_t(out.raw[size_t(r) * size_t(view.width) + size_t(c)]) >= x.threshold;
      },
      [&](int c, int r, const LmipRay& ray) {
        if (!ray.climbing) return;
        const size_t i = size_t(r) * size_t(view.width) + size_t(c);
        out.raw[i] = ray.best;
        if (depth) depth->mm[i] = float(ray.at.distance(distance));
      });
}

void Engine::render_mida(const ViewSetup& view, const MidaParams& p, int threads_now, ColorImage& out,
                         DepthImage* depth, RenderCounters* counters, const std::atomic<bool>* cancel) const {
  check_render(view, threads_now);
  check_mip_view(view, "mida");
  if (!sched_.bricked) {
    out = render_mida_reference(*plain_, view, p, depth);
    return;
  }
  check_whole("mida");
  check_file();
  const MidaContext x = make_mida_context(p, info_);
  out = ColorImage{};
  out.width = view.width, out.height = view.height;
  out.rgba.assign(size_t(view.width) * size_t(view.height) * 4, 0.0f);
  if (depth) *depth = DepthImage{view.width, view.height, std::vector<float>(out.rgba.size() / 4, NAN)};
  const ViewerDistance distance(view);
  const bool tri = view.sampling == Sampling::Trilinear;
  std::vector<uint16_t> mip(size_t(view.width) * size_t(view.height));  // each ray's largest sample
  render_into(view, threads_now, mip.data(), counters, cancel);
  walk<MidaRay>(
      view, threads_now, counters, cancel,
      [&](int c, int r, MidaRay& ray) {
        ray.ctx = &x;
        ray.set_top(mip[size_t(r) * size_t(view.width) + size_t(c)]);
        ray.vr = vrt_ray(view, x.t, c, r, tri ? 0 : view.ray(c, r).m);
        return true;
      },
      [&](int c, int r, const MidaRay& ray) {
        const size_t i = size_t(r) * size_t(view.width) + size_t(c);
        ray.result(&out.rgba[i * 4]);
        if (depth && ray.half) depth->mm[i] = float(ray.at.distance(distance));
      });
}

}  // namespace mipcast
