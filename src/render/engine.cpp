// Block traversal and scheduling of the fast engine. The geometry comes from ViewSetup (geometry.cpp),
// the sampling from sampling.hpp (scalar) and kernel.cpp (SIMD); this file only decides which samples
// each block takes, in which order blocks run, and on which thread.
#include "src/render/engine.hpp"

#include <tbb/info.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <numeric>
#include <type_traits>

#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/reducer.hpp"
#include "src/render/segment.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {

const char* level_name(EngineLevel l) {
  switch (l) {
    case EngineLevel::Simple:
      return "simple";
    case EngineLevel::Blocked:
      return "blocked";
    case EngineLevel::Superscalar:
      return "superscalar";
    case EngineLevel::Skipping:
      return "skipping";
    case EngineLevel::Parallel:
      return "parallel";
  }
  return "?";
}

EngineLevel parse_level(const std::string& s) {
  for (EngineLevel l : {EngineLevel::Simple, EngineLevel::Blocked, EngineLevel::Superscalar, EngineLevel::Skipping,
                        EngineLevel::Parallel})
    if (s == level_name(l)) return l;
  throw Error("engine level", "unknown level '" + s + "' (simple, blocked, superscalar, skipping, parallel)");
}

Schedule schedule_of(EngineLevel level, int block, int threads) {
  Schedule s;
  s.block = block;
  s.bricked = level != EngineLevel::Simple;
  s.simd = level >= EngineLevel::Superscalar;
  s.skipping = level >= EngineLevel::Skipping;
  s.threads = level == EngineLevel::Parallel ? threads : 1;
  s.exchange = level == EngineLevel::Parallel;
  return s;
}

// Workers' images kept between renders: fresh pages for every frame cost more than a fast frame's rays.
struct Engine::Scratch {
  template <class T>
  struct Pool {
    std::mutex m;
    std::vector<std::vector<T>> free;
    std::vector<T> take() {
      std::lock_guard<std::mutex> lock(m);
      if (free.empty()) return {};
      std::vector<T> buf = std::move(free.back());
      free.pop_back();
      return buf;
    }
    void give(std::vector<T> buf) {
      std::lock_guard<std::mutex> lock(m);
      if (free.size() < 64) free.push_back(std::move(buf));
    }
  };
  Pool<uint16_t> u16;
  Pool<SumCount> sums;
  template <class T>
  Pool<T>& pool() {
    if constexpr (std::is_same_v<T, uint16_t>)
      return u16;
    else
      return sums;
  }
};

// Out of core (bricks mapped from a file larger than half the memory limit): the blocks cast since the last release;
// once they pass the budget, their pages leave this process's mapping in one call (the page cache keeps them, and a
// later touch maps them again), so resident memory stays near the budget however large the file.
struct Engine::Residency {
  size_t budget;
  std::mutex m;
  std::vector<size_t> cast;
  size_t bytes = 0;
  void note(const BrickedVolume& bv, size_t b) {
    std::vector<size_t> go;
    {
      std::lock_guard<std::mutex> lock(m);
      cast.push_back(b);
      bytes += bv.block_elems * sizeof(uint16_t);
      if (bytes <= budget) return;
      go.swap(cast);
      bytes = 0;
    }
    std::vector<std::pair<const void*, const void*>> ranges;
    for (size_t k : go) ranges.emplace_back(bv.block(k), bv.block(k) + bv.block_elems);
    release_pages(ranges);
  }
};

namespace {

void check_volume(const Volume& v) {
  check_dims("volume", v.dims, 0, 0);
  if (v.raw.size() != v.voxel_count())
    throw Error("volume",
                "holds " + std::to_string(v.raw.size()) + " voxels, its dims need " + std::to_string(v.voxel_count()));
}

}  // namespace

void Engine::check_options() {
  check_renderer_options(opt_);
  target_ = simd_target_named(opt_.simd_target);
}

Engine::Engine(Volume&& vol, const EngineOptions& opt) : Engine(vol, opt, true) {}

Engine::Engine(const Volume& vol, const EngineOptions& opt) : Engine(const_cast<Volume&>(vol), opt, false) {}

Engine::Engine(Volume&& part, const PartOf& whole, const EngineOptions& opt) : Engine(part, opt, true, &whole) {}

Engine::Engine(Volume& vol, const EngineOptions& opt, bool consume, const PartOf* part)
    : opt_(opt), sched_(resolve_schedule(opt)), scratch_(std::make_unique<Scratch>()) {
  check_options();
  check_volume(vol);
  info_ = volume_info(vol);
  if (part && !sched_.bricked) throw Error("part", "a part of a volume needs a bricked level");
  if (!sched_.bricked) {
    plain_ = consume ? std::move(vol) : vol;
    plain_->update_range();
    info_ = volume_info(*plain_);
    return;
  }
  BrickSource src = source_of(vol);
  if (consume) src.consume = &vol;  // the only write: a consumed volume's pages are given back
  if (part) src.place = part->place;
  build(src);
  if (consume) std::vector<uint16_t>().swap(vol.raw);
  if (part) {
    if (info_.min_raw < part->min_raw || info_.max_raw > part->max_raw || part->min_raw > part->max_raw)
      throw Error("part", "its values " + std::to_string(info_.min_raw) + ".." + std::to_string(info_.max_raw) +
                              " (raw) lie outside the whole volume's range " + std::to_string(part->min_raw) + ".." +
                              std::to_string(part->max_raw));
    info_.dims = part->place.whole_dims;
    info_.min_raw = bricks_.min_raw = part->min_raw;
    info_.max_raw = bricks_.max_raw = part->max_raw;
  }
}

Engine::Engine(const VolumeBuffer& buf, const EngineOptions& opt)
    : opt_(opt), sched_(resolve_schedule(opt)), scratch_(std::make_unique<Scratch>()) {
  check_options();
  check_buffer(buf);
  if (!sched_.bricked) {
    plain_ = to_volume(buf, opt.memory_limit);
    info_ = volume_info(*plain_);
    return;
  }
  build(source_of(buf));
  info_.dims = buf.dims;
  info_.spacing = buf.spacing;
  info_.type = buf.type == ScalarType::I16 ? ValueType::I16 : ValueType::U16;
  info_.map = buf.map;
}

void Engine::build(const BrickSource& src) {
  const auto t0 = std::chrono::steady_clock::now();
  bricks_ = BrickedVolume::build(src, sched_.block, opt_.memory_limit, opt_.progress);
  order_blocks();
  info_.min_raw = bricks_.min_raw;
  info_.max_raw = bricks_.max_raw;
  brick_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

Engine::Engine(BrickedVolume&& bricks, const VolumeInfo& info, const EngineOptions& opt)
    : opt_(opt), sched_(resolve_schedule(opt)), info_(info), scratch_(std::make_unique<Scratch>()) {
  opt_.block = sched_.block = bricks.B;
  if (opt_.schedule) opt_.schedule->block = bricks.B;
  check_options();
  if (!sched_.bricked) {
    plain_ = volume_from_bricks(bricks, info);
    if (const MappingWatch* w = bricks.data.watch()) w->check();
    return;
  }
  bricks_ = std::move(bricks);
  order_blocks();
  const size_t limit = opt.memory_limit ? opt.memory_limit : available_memory();
  if (bricks_.data.mapped() && bricks_.data.size() * sizeof(uint16_t) > limit / 2) {
    residency_ = std::make_unique<Residency>();
    residency_->budget = limit / 2;
  }
}

void Engine::order_blocks() {
  // Block orders do not depend on the view: decreasing max (MIP) and increasing min (MinIP) where skipping,
  // storage order otherwise.
  order_plain_ = bricks_.stored();
  if (sched_.skipping) {
    order_max_ = order_min_ = order_plain_;
    std::stable_sort(order_max_.begin(), order_max_.end(),
                     [&](size_t a, size_t b) { return bricks_.block_max[a] > bricks_.block_max[b]; });
    std::stable_sort(order_min_.begin(), order_min_.end(),
                     [&](size_t a, size_t b) { return bricks_.block_min[a] < bricks_.block_min[b]; });
  }
}

Engine::~Engine() = default;

int Engine::threads() const {
  if (!sched_.bricked) return 1;
  return sched_.threads > 0 ? sched_.threads : tbb::info::default_concurrency();
}

namespace {

/// Narrows [ka, kb] to the k with lo <= base + k * d <= hi, exactly (the valid k form one interval): a
/// floating-point estimate (1 / d computed once) widened by one on each side, then shrunk with integer checks.
struct Clip {
  int64_t d = 0;
  double inv_d = 0;  // 1 / d (unused when d == 0)
  Clip() = default;
  explicit Clip(int64_t step) : d(step), inv_d(step ? 1.0 / double(step) : 0.0) {}
  void operator()(int64_t base, int64_t lo, int64_t hi, int64_t& ka, int64_t& kb) const {
    if (ka > kb) return;
    if (d == 0) {
      if (base < lo || base > hi) kb = ka - 1;
      return;
    }
    auto clamp_i64 = [](double x) { return int64_t(std::clamp(x, -4.0e18, 4.0e18)); };
    double t1 = double(lo - base) * inv_d, t2 = double(hi - base) * inv_d;
    if (d < 0) std::swap(t1, t2);
    ka = std::max(ka, clamp_i64(std::ceil(t1)) - 1);
    kb = std::min(kb, clamp_i64(std::floor(t2)) + 1);
    auto ok = [&](int64_t k) {
      const int64_t p = base + k * d;
      return p >= lo && p <= hi;
    };
    while (ka <= kb && !ok(ka)) ++ka;
    while (kb >= ka && !ok(kb)) --kb;
  }
};

// The reduction of one segment with the schedule's kernel.
template <class R>
typename R::Acc cast_segment(const Segment& s, bool simd, SimdTarget t) {
  if (!simd) return cast_scalar<R>(s);
  if constexpr (R::kOp == Op::Sum)
    return {cast_simd_sum(t, s), uint64_t(s.count)};
  else
    return cast_simd(t, s, R::kOp);
}

// The reduction of a trilinear segment with the schedule's kernel.
template <class R>
typename R::Acc cast_tri_segment(const TriSegment& s, bool simd, SimdTarget t) {
  if (!simd) return cast_tri_scalar<R>(s);
  if constexpr (R::kOp == Op::Sum)
    return {cast_tri_simd_sum(t, s), uint64_t(s.count)};
  else
    return cast_tri_simd(t, s, R::kOp);
}

template <class R>
void cast_column(const ColumnJobT<typename R::Acc>& j, bool simd, SimdTarget t) {
  if (!simd) return cast_column_scalar<R>(j);
  if constexpr (R::kOp == Op::Sum)
    cast_column_simd(t, j);
  else
    cast_column_simd(t, j, R::kOp);
}

// Whether samples within `bound` can change some accumulator of a run (skipping reducers).
template <class R>
bool any_may_change(uint16_t bound, const typename R::Acc* p, size_t n) {
  if constexpr (R::kOp == Op::Max) {
    uint16_t low = 65535;
    for (size_t i = 0; i < n; ++i) low = std::min(low, p[i]);
    return R::may_change(bound, low);
  } else {
    uint16_t high = 0;
    for (size_t i = 0; i < n; ++i) high = std::max(high, p[i]);
    return R::may_change(bound, high);
  }
}

// The rows r of an image column whose value base + k dk + r dr lies in [lo, hi], plane after plane (k, k + 1, ...):
// exact integer bounds ceil((lo - B) / dr) and floor((hi - B) / dr) (for dr > 0; mirrored for dr < 0), kept as
// quotient and remainder and advanced by the step's quotient and remainder, so a plane costs a few additions.
class RowRange {
 public:
  /// What depends only on dk and dr (a division), shared by the columns of a view.
  struct Step {
    bool flat = true;
    int64_t dk = 0, dr = 0, d = 1, sq = 0, sr = 0;
  };
  static Step step_of(int64_t dk, int64_t dr) {
    Step s;
    s.flat = dr == 0;
    s.dk = dk, s.dr = dr;
    if (s.flat) return s;
    s.d = dr > 0 ? dr : -dr;
    divide(dr > 0 ? -dk : dk, s.d, s.sq, s.sr);
    return s;
  }
  RowRange(int64_t base, int64_t dk, int64_t dr, int64_t lo, int64_t hi) : RowRange(step_of(dk, dr), base, lo, hi) {}
  RowRange(const Step& s, int64_t base, int64_t lo, int64_t hi) {
    flat_ = s.flat;
    if (flat_) {
      base_ = base, dk_ = s.dk, lo_ = lo, hi_ = hi;
      return;
    }
    d_ = s.d, sq_ = s.sq, sr_ = s.sr;
    // dr > 0: lo - B <= r dr <= hi - B; dr < 0: B - hi <= r |dr| <= B - lo. B moves by dk per plane.
    divide(s.dr > 0 ? lo - base : base - hi, d_, qa_, ra_);
    divide(s.dr > 0 ? hi - base : base - lo, d_, qb_, rb_);
  }
  /// The rows of the current plane within [a, b] (empty: a > b).
  void clamp(int64_t& a, int64_t& b) const {
    if (flat_) {
      const int64_t v = base_ + k_ * dk_;
      if (v < lo_ || v > hi_) b = a - 1;
      return;
    }
    a = std::max(a, qa_ + (ra_ > 0 ? 1 : 0));
    b = std::min(b, qb_);
  }
  void next() {
    ++k_;
    if (flat_) return;
    step(qa_, ra_);
    step(qb_, rb_);
  }

 private:
  static void divide(int64_t n, int64_t d, int64_t& q, int64_t& r) {  // n = q d + r, 0 <= r < d
    q = n / d;
    r = n - q * d;
    if (r < 0) r += d, --q;
  }
  void step(int64_t& q, int64_t& r) const {
    q += sq_;
    r += sr_;
    if (r >= d_) r -= d_, ++q;
  }
  bool flat_ = false;
  int64_t d_ = 1, qa_ = 0, ra_ = 0, qb_ = 0, rb_ = 0, sq_ = 0, sr_ = 0;
  int64_t base_ = 0, dk_ = 0, lo_ = 0, hi_ = 0, k_ = 0;
};

// Which samples each block takes (the view's sample set intersected with the block's), and casting them.
template <class R>
struct Traversal {
  using Acc = typename R::Acc;
  const BrickedVolume& bv;
  const ViewSetup& view;
  bool skip;
  bool simd;
  SimdTarget target;
  bool column;         // image stored by columns: the column path (ColumnJob) or the tilted column path (TiltJob)
  int32_t tilt_group;  // > 0: the tilted column path (TiltJob), with this many rows per group
  bool tri;            // trilinear sampling (cast_trilinear)
  bool steep;          // the steep path (cast_steep)
  VolumeRange range;
  Vec3 C{}, spacing{};
  Clip clip[2], slab_clip, tri_clip[3], tri_slab_clip;
  // The tilted column paths' row intervals: within the block's z cells, and within the slab.
  RowRange::Step tilt_step, slab_step;
  // The tilted column path's kernels test which rows have samples on their positions (TiltJobT::lane_bounds): without
  // a slab, and when a row's z over a block's planes stays within 256 voxels of the block's (z moves at most
  // ceil(|D[1]|) voxels per plane, over at most B + 1 planes).
  bool lane_bounds = false;

  Traversal(const BrickedVolume& b, const ViewSetup& v, bool skip_, bool simd_, SimdTarget target_, bool column_,
            int32_t tilt_group_, bool steep_)
      : bv(b),
        view(v),
        skip(skip_ && R::kSkips),
        simd(simd_),
        target(target_),
        column(column_ || tilt_group_ > 0),
        tilt_group(tilt_group_),
        tri(v.sampling == Sampling::Trilinear),
        steep(steep_),
        range{b.min_raw, b.max_raw, b.bias},
        clip{Clip(v.D[0]), Clip(v.D[1])},
        slab_clip(v.S.d),
        tri_clip{Clip(v.tri[0].d), Clip(v.tri[1].d), Clip(v.tri[2].d)},
        tri_slab_clip(v.tri_slab.d),
        tilt_step(tri ? RowRange::step_of(v.tri[2].d, v.tri[2].er) : RowRange::step_of(v.D[1], v.Er[1])),
        slab_step(tri ? RowRange::step_of(v.tri_slab.d, v.tri_slab.er) : RowRange::step_of(v.S.d, v.S.er)) {
    if (tilt_group > 0 && !tri && !v.has_slab && !tilt_step.flat) {
      const int64_t move = (std::abs(v.D[1]) >> kFracBits) + 1;
      lane_bounds = (bv.B + 1) * (move + 2) + 2 < 256;
    }
    for (int a = 0; a < 3; ++a) {  // index -> mm, for projecting block corners
      spacing[a] = bv.spacing[a];
      C[a] = (bv.dims[a] - 1) * bv.spacing[a] / 2.0;
    }
  }

  // Index of pixel (r, c) in the working image: by rows, or by columns on the column path.
  size_t pix(int r, int c) const {
    return column ? size_t(c) * size_t(view.height) + size_t(r) : size_t(r) * size_t(view.width) + size_t(c);
  }

  // Narrows [ka, kb] to the planes where pixel (c, r) has samples in a block with in-plane bounds lo, hi.
  void ray_range(int c, int r, const int64_t* lo, const int64_t* hi, int64_t& ka, int64_t& kb) const {
    for (int s = 0; s < 2; ++s) clip[s](view.E[s] + c * view.Ec[s] + r * view.Er[s], lo[s], hi[s], ka, kb);
    if (view.has_slab) slab_clip(view.S.e + c * view.S.ec + r * view.S.er, view.slab_lo, view.slab_hi, ka, kb);
  }

  const uint16_t* block(size_t b) const { return bv.block(b); }

  // Where block b's samples lie: along each axis its planes pk_lo..pk_hi and its in-plane fixed-point bounds
  // plo..phi (all within the view's sample set); for the view's principal axis m and in-plane axes q, k_lo..k_hi
  // and lo..hi; and its pixel footprint c0..c1, r0..r1 (empty: c0 > c1).
  struct Place {
    int64_t o[3];
    int64_t pk_lo[3], pk_hi[3], plo[3], phi[3];
    int64_t k_lo, k_hi, lo[2], hi[2];
    int c0, c1, r0, r1;
  };
  Place place(size_t b) const {
    Place p;
    p.c0 = 0, p.c1 = -1, p.r0 = 0, p.r1 = -1;
    const int64_t bi[3] = {int64_t(b) % bv.nblocks[0], (int64_t(b) / bv.nblocks[0]) % bv.nblocks[1],
                           int64_t(b) / (bv.nblocks[0] * bv.nblocks[1])};
    int64_t box_lo[3], box_hi[3];  // the voxels this block's samples may touch, within the view's box
    for (int a = 0; a < 3; ++a) {
      p.o[a] = bi[a] * bv.B;
      // The last block along an axis also owns the volume's last voxel plane.
      const bool last = bi[a] == bv.nblocks[a] - 1;
      const int64_t top = last ? bv.dims[a] - 1 : p.o[a] + bv.B;
      box_lo[a] = std::max(p.o[a], view.box.lo[a]);
      box_hi[a] = std::min(top, view.box.hi[a]);
      if (box_lo[a] > box_hi[a]) return p;
      p.pk_lo[a] = box_lo[a];
      p.pk_hi[a] = std::min(last ? bv.dims[a] - 1 : p.o[a] + bv.B - 1, view.box.hi[a]);
      p.plo[a] = box_lo[a] << kFracBits;
      p.phi[a] = std::min(last ? (bv.dims[a] - 1) << kFracBits : ((p.o[a] + bv.B) << kFracBits) - 1,
                          view.box.hi[a] << kFracBits);
    }
    if (!view.perspective) {
      p.k_lo = p.pk_lo[view.m];
      p.k_hi = p.pk_hi[view.m];
      if (p.k_lo > p.k_hi) return p;
      for (int s = 0; s < 2; ++s) {
        p.lo[s] = p.plo[view.q[s]];
        p.hi[s] = p.phi[view.q[s]];
        if (p.lo[s] > p.hi[s]) return p;
      }
    }
    // Footprint: the corners of the block's part of the box projected onto the image, widened by a pixel (for a
    // perspective camera, the whole image when a corner is not in front of the eye).
    double cmin = 1e300, cmax = -1e300, rmin = 1e300, rmax = -1e300, fmin = 1e300, fmax = -1e300;
    bool behind = false;  // a corner not in front of the eye
    for (int corner = 0; corner < 8; ++corner) {
      double A = 0, Bu = 0, F = 0;
      for (int a = 0; a < 3; ++a) {
        const double X = double((corner >> a) & 1 ? box_hi[a] : box_lo[a]) * spacing[a] - C[a];
        A += X * view.cam.r[a];
        Bu += X * view.cam.u[a];
        F += X * view.cam.f[a];
      }
      fmin = std::min(fmin, F);
      fmax = std::max(fmax, F);
      double scale = 1 / view.pixel;
      if (view.perspective) {
        const double depth = F + view.eye_distance;
        if (depth <= 1e-6 * view.eye_distance) behind = true;
        scale = 1 / (std::max(depth, 1e-6 * view.eye_distance) * view.tan_pixel);
      }
      const double c = A * scale + view.width / 2.0 - 0.5, r = view.height / 2.0 - 0.5 - Bu * scale;
      cmin = std::min(cmin, c);
      cmax = std::max(cmax, c);
      rmin = std::min(rmin, r);
      rmax = std::max(rmax, r);
    }
    if (behind) cmin = rmin = -1e300, cmax = rmax = 1e300;
    p.c0 = int(std::clamp(std::floor(cmin) - 1, 0.0, double(view.width)));
    p.c1 = int(std::clamp(std::ceil(cmax) + 1, -1.0, view.width - 1.0));
    p.r0 = int(std::clamp(std::floor(rmin) - 1, 0.0, double(view.height)));
    p.r1 = int(std::clamp(std::ceil(rmax) + 1, -1.0, view.height - 1.0));
    if (view.has_slab && p.c0 <= p.c1 && p.r0 <= p.r1) {
      if (!view.perspective && !tri) {
        // The slab distance is linear in (c, r, k): its exact extremes over the footprint and planes are at corners.
        int64_t smin = INT64_MAX, smax = INT64_MIN;
        for (int corner = 0; corner < 8; ++corner) {
          const int64_t d = view.S.at(corner & 1 ? p.c1 : p.c0, corner & 2 ? p.r1 : p.r0, corner & 4 ? p.k_hi : p.k_lo);
          smin = std::min(smin, d);
          smax = std::max(smax, d);
        }
        if (smax < view.slab_lo || smin > view.slab_hi) p.c1 = p.c0 - 1;
        // The planes where some pixel of the footprint has slab samples: S.e + cr + k S.d within the slab for
        // some cr = c S.ec + r S.er of the footprint.
        const int64_t cr[4] = {p.c0 * view.S.ec + p.r0 * view.S.er, p.c1 * view.S.ec + p.r0 * view.S.er,
                               p.c0 * view.S.ec + p.r1 * view.S.er, p.c1 * view.S.ec + p.r1 * view.S.er};
        const auto [crmin, crmax] = std::minmax({cr[0], cr[1], cr[2], cr[3]});
        slab_clip(view.S.e, view.slab_lo - crmax, view.slab_hi - crmin, p.k_lo, p.k_hi);
        if (p.k_lo > p.k_hi) p.c1 = p.c0 - 1;
      } else {
        // The samples lie in the block's box, whose distances along f span fmin..fmax (a margin for rounding).
        const double margin = 1e-6 * (view.eye_distance + 1) + (tri ? view.step : 0.0),
                     lo = std::ldexp(double(view.slab_lo), -kFracBits),
                     hi = std::ldexp(double(view.slab_hi), -kFracBits);
        if (fmax < lo - margin || fmin > hi + margin) p.c1 = p.c0 - 1;
      }
    }
    return p;
  }

  // True when some accumulator of the footprint can be changed by samples within `bound` (early exit; the inner
  // loop runs over contiguous pixels).
  bool footprint_may_change(const Place& p, const std::vector<Acc>& img, uint16_t bound) const {
    const int n_out = column ? p.c1 - p.c0 + 1 : p.r1 - p.r0 + 1, n_in = column ? p.r1 - p.r0 + 1 : p.c1 - p.c0 + 1;
    for (int i = 0; i < n_out; ++i) {
      const Acc* run = img.data() + (column ? pix(p.r0, p.c0 + i) : pix(p.r0 + i, p.c0));
      if (any_may_change<R>(bound, run, size_t(n_in))) return true;
    }
    return false;
  }

  // False when block b has no samples in the view or (skipping) cannot change any pixel of its footprint.
  // Skipping reducers only move accumulators toward their bound, so a false answer stays true for the frame.
  bool may_change(size_t b, const Place& p, const std::vector<Acc>& img) const {
    if (p.c0 > p.c1 || p.r0 > p.r1) return false;
    if constexpr (R::kSkips) {
      if (!skip) return true;
      const uint16_t bound = R::bound(bv.block_min[b], bv.block_max[b]);
      return R::may_change(bound, R::settled(range)) && footprint_may_change(p, img, bound);
    }
    return true;
  }

  // Starts prefetching block b if it may be cast, and says whether it may.
  // Only the planes the view reads where they are long runs (plane axis x or y; blocks store z fastest).
  bool prefetch(size_t b, const Place& pl, const std::vector<Acc>& img, Prefetcher& pf) const {
    const bool may = may_change(b, pl, img);
    if (!may) {
      pf.start(nullptr, 0);
    } else if (view.perspective || tri || view.m == 2) {  // (a perspective Place has no k_lo, k_hi)
      pf.start(block(b), bv.block_elems);
    } else {
      const size_t E = size_t(bv.B + 1), planes = size_t(pl.k_hi - pl.k_lo + 1), k0 = size_t(pl.k_lo - pl.o[view.m]);
      if (view.m == 0)
        pf.start(block(b) + k0 * E * E, planes * E * E, 0, 1);
      else
        pf.start(block(b) + k0 * E, planes * E, E * E, E);
    }
    return may;
  }

  // The fields every column job of a block shares.
  void start_job(ColumnJobBase<Acc>& job, const uint16_t* block, const int32_t* stride, uint16_t bound,
                 Prefetcher& pf) const {
    job.block = block;
    job.su = stride[view.q[0]];
    job.sm = stride[view.m];
    job.du = view.D[0];
    job.skip = skip;
    job.bound = bound;
    job.prefetch = &pf;
  }

  // Image column c's planes in the block, ka..kb, from its fixed u position (false: none); gives the job the
  // column's share of the next block's prefetch.
  bool column_planes(const Place& pl, int c, const Prefetcher& pf, ColumnJobBase<Acc>& job, int64_t& ka,
                     int64_t& kb) const {
    job.prefetch_lines = int32_t(pf.remaining() / size_t(pl.c1 - c + 1) + 1);
    ka = pl.k_lo, kb = pl.k_hi;
    clip[0](view.E[0] + c * view.Ec[0], pl.lo[0], pl.hi[0], ka, kb);
    return ka <= kb;
  }

  // The job of image column c over planes ka..kb, into the accumulators from `pixels` on.
  void place_job(ColumnJobBase<Acc>& job, const Place& pl, int c, Acc* pixels, int64_t ka, int64_t kb) const {
    job.pixels = pixels;
    job.pu = view.E[0] + c * view.Ec[0] + ka * view.D[0] - (int64_t(pl.o[view.q[0]]) << kFracBits);
    job.k0 = int32_t(ka - pl.o[view.m]);
    job.count = int32_t(kb - ka + 1);
  }

  // The column path: rows have a fixed z position (independent of column and plane), columns a fixed u range of
  // planes (and, with a slab, a fixed range of planes: the slab distance does not depend on the row).
  void cast_columns(const Place& pl, const uint16_t* block, const int32_t* stride, uint16_t bound,
                    std::vector<Acc>& img, Prefetcher& pf, uint64_t& samples) const {
    int ra = pl.r1 + 1, rb = pl.r0 - 1;
    for (int r = pl.r0; r <= pl.r1; ++r) {
      const int64_t pv = view.E[1] + r * view.Er[1];
      if (pv >= pl.lo[1] && pv <= pl.hi[1]) ra = std::min(ra, r), rb = std::max(rb, r);
    }
    if (ra > rb) return;
    const int rows = rb - ra + 1;
    thread_local std::vector<int32_t> iv;  // kept between blocks: no allocation per block
    thread_local std::vector<float> wv;
    iv.resize(static_cast<size_t>(rows));
    wv.resize(static_cast<size_t>(rows));
    const int64_t vbase = int64_t(pl.o[view.q[1]]) << kFracBits;
    for (int r = ra; r <= rb; ++r) {
      const int64_t pv = view.E[1] + r * view.Er[1] - vbase;
      iv[size_t(r - ra)] = int32_t(pv >> kFracBits);
      wv[size_t(r - ra)] = weight_of(pv);
    }
    ColumnJobT<Acc> job;
    start_job(job, block, stride, bound, pf);
    job.rows = rows;
    job.iv = iv.data();
    job.wv = wv.data();
    for (int c = pl.c0; c <= pl.c1; ++c) {
      int64_t ka, kb;
      if (!column_planes(pl, c, pf, job, ka, kb)) continue;
      if (view.has_slab) slab_clip(view.S.e + c * view.S.ec, view.slab_lo, view.slab_hi, ka, kb);
      if (ka > kb) continue;
      Acc* column_pixels = img.data() + pix(ra, c);  // the image is stored by columns here
      if constexpr (R::kSkips)
        if (skip && !any_may_change<R>(bound, column_pixels, size_t(rows))) continue;
      place_job(job, pl, c, column_pixels, ka, kb);
      samples += uint64_t(rows) * uint64_t(job.count);
      cast_column<R>(job, simd, target);
    }
  }

  // The rows of an image column that have a sample on each of `count` planes (or trilinear samples) in turn: those
  // of the footprint within the block's row range and, with a slab, the slab's. ra[i]..rb[i] come back relative to
  // the first row with any sample, rmin; n counts the samples. Returns the number of rows from rmin to the last one
  // with a sample (0: none).
  int column_rows(const Place& pl, RowRange in_block, RowRange in_slab, size_t count, std::vector<int32_t>& ra,
                  std::vector<int32_t>& rb, int64_t& rmin, int64_t& n) const {
    ra.resize(count);
    rb.resize(count);
    int32_t* a = ra.data();
    int32_t* b = rb.data();
    // The intervals first, then their extent and size (kept out of the stepping loop, whose state then stays in
    // registers).
    for (size_t i = 0; i < count; ++i, in_block.next(), in_slab.next()) {
      int64_t lo = pl.r0, hi = pl.r1;
      in_block.clamp(lo, hi);
      if (view.has_slab) in_slab.clamp(lo, hi);
      a[i] = int32_t(lo);
      b[i] = int32_t(hi);
    }
    int32_t lo = pl.r1 + 1, hi = pl.r0 - 1;
    int64_t total = 0;
    for (size_t i = 0; i < count; ++i) {  // branch-free: empty intervals count for nothing
      const bool some = a[i] <= b[i];
      lo = std::min(lo, some ? a[i] : INT32_MAX);
      hi = std::max(hi, some ? b[i] : INT32_MIN);
      total += some ? b[i] - a[i] + 1 : 0;
    }
    rmin = lo, n = total;
    if (lo > hi) return 0;
    for (size_t i = 0; i < count; ++i) a[i] -= lo, b[i] -= lo;
    return hi - lo + 1;
  }

  // The tilted column path (principal axis x or y, any elevation): on each plane the rows of a column sample one
  // pair of z lines; which rows have samples on a plane (z within the block, slab) is an interval found exactly.
  void cast_tilted_columns(const Place& pl, const uint16_t* block, const int32_t* stride, uint16_t bound,
                           std::vector<Acc>& img, Prefetcher& pf, uint64_t& samples) const {
    thread_local std::vector<int32_t> ra, rb;
    const int64_t vbase = int64_t(pl.o[view.q[1]]) << kFracBits;
    TiltJobT<Acc> job;
    start_job(job, block, stride, bound, pf);
    job.dv_row = view.Er[1];
    job.dv_plane = view.D[1];
    job.group = tilt_group;
    const int64_t lo = pl.lo[1] - vbase, hi = pl.hi[1] - vbase;  // the block's z cells, local
    job.lane_bounds = lane_bounds;
    job.lo8 = uint32_t(lo >> 8);
    job.hi8 = uint32_t(hi >> 8);
    job.hi_low = uint32_t(hi & 255);
    int64_t counted = 0;
    job.counted = &counted;
    for (int c = pl.c0; c <= pl.c1; ++c) {
      int64_t ka, kb;
      if (!column_planes(pl, c, pf, job, ka, kb)) continue;
      const int64_t base = view.E[1] + c * view.Ec[1];
      int64_t rmin, rows, n = 0;  // n: the samples, counted here with row intervals, by the kernel with lane bounds
      if (lane_bounds) {
        // The rows whose z positions over planes ka..kb reach the block's z cells (a few may have no sample there):
        // each bound of a plane's rows is monotone in the plane, so the first and the last plane give them.
        int64_t a0 = INT32_MIN, b0 = INT32_MAX, a1 = INT32_MIN, b1 = INT32_MAX;
        RowRange(tilt_step, base + ka * view.D[1], pl.lo[1], pl.hi[1]).clamp(a0, b0);
        RowRange(tilt_step, base + kb * view.D[1], pl.lo[1], pl.hi[1]).clamp(a1, b1);
        rmin = std::max<int64_t>(pl.r0, std::min(a0, a1));
        rows = std::min<int64_t>(pl.r1, std::max(b0, b1)) - rmin + 1;
      } else {
        rows = column_rows(pl, RowRange(tilt_step, base + ka * view.D[1], pl.lo[1], pl.hi[1]),
                           RowRange(slab_step, view.S.e + c * view.S.ec + ka * view.S.d, view.slab_lo, view.slab_hi),
                           size_t(kb - ka + 1), ra, rb, rmin, n);
        job.ra = ra.data();
        job.rb = rb.data();
      }
      if (rows <= 0) continue;
      Acc* column_pixels = img.data() + pix(int(rmin), c);  // the image is stored by columns here
      if constexpr (R::kSkips)
        if (skip && !any_may_change<R>(bound, column_pixels, size_t(rows))) continue;
      job.rows = int32_t(rows);
      place_job(job, pl, c, column_pixels, ka, kb);
      job.pv = base + ka * view.D[1] + rmin * view.Er[1] - vbase;
      samples += uint64_t(n);
      if constexpr (R::kOp == Op::Sum)
        cast_tilt_simd(target, job);
      else
        cast_tilt_simd(target, job, R::kOp);
    }
    samples += uint64_t(counted);
  }

  // Trilinear samples on vertical sample planes (docs/geometry.md): the rows of an image column share each sample's x
  // and y, so on each sample the rows take their z neighbours from one window of four z lines, like the tilted
  // column path's planes. Which samples of the column lie within the block's x and y cells is an interval; which
  // rows have a sample within its z cells (and the slab), an interval per sample found exactly.
  void cast_tri_columns(const Place& pl, const uint16_t* block, const int32_t* stride, uint16_t bound,
                        std::vector<Acc>& img, Prefetcher& pf, uint64_t& samples) const {
    constexpr int64_t kMaxSamples = 16384;  // per job: the kernels' 32-bit lane sums stay exact
    thread_local std::vector<int32_t> ra, rb;
    TriColumnJobT<Acc> job;
    job.block = block;
    job.sx = stride[0];
    job.sy = stride[1];
    job.dx = view.tri[0].d;
    job.dy = view.tri[1].d;
    job.dv_row = view.tri[2].er;
    job.dv_plane = view.tri[2].d;
    job.group = tilt_group;
    job.skip = skip;
    job.bound = bound;
    job.prefetch = &pf;
    const int64_t base[3] = {pl.o[0] << kFracBits, pl.o[1] << kFracBits, pl.o[2] << kFracBits};
    const Linear &X = view.tri[0], &Y = view.tri[1], &Z = view.tri[2], &S = view.tri_slab;
    for (int c = pl.c0; c <= pl.c1; ++c) {
      int64_t ja = 0, jb = view.tri_count - 1;
      tri_clip[0](X.e + c * X.ec, pl.plo[0], pl.phi[0], ja, jb);
      tri_clip[1](Y.e + c * Y.ec, pl.plo[1], pl.phi[1], ja, jb);
      job.prefetch_lines = int32_t(pf.remaining() / size_t(pl.c1 - c + 1) + 1);
      for (int64_t j0 = ja; j0 <= jb; j0 += kMaxSamples) {
        const size_t count = size_t(std::min(jb - j0 + 1, kMaxSamples));
        int64_t rmin, n;
        const int rows = column_rows(pl, RowRange(tilt_step, Z.e + c * Z.ec + j0 * Z.d, pl.plo[2], pl.phi[2]),
                                     RowRange(slab_step, S.e + c * S.ec + j0 * S.d, view.slab_lo, view.slab_hi), count,
                                     ra, rb, rmin, n);
        if (rows == 0) continue;
        Acc* column_pixels = img.data() + pix(int(rmin), c);  // the image is stored by columns here
        if constexpr (R::kSkips)
          if (skip && !any_may_change<R>(bound, column_pixels, size_t(rows))) continue;
        job.ra = ra.data();
        job.rb = rb.data();
        job.rows = rows;
        job.count = int32_t(count);
        job.pixels = column_pixels;
        job.px = X.e + c * X.ec + j0 * X.d - base[0];
        job.py = Y.e + c * Y.ec + j0 * Y.d - base[1];
        job.pv = Z.e + c * Z.ec + j0 * Z.d + rmin * Z.er - base[2];
        samples += uint64_t(n);
        if constexpr (R::kOp == Op::Sum)
          cast_tri_column_simd(target, job);
        else
          cast_tri_column_simd(target, job, R::kOp);
      }
    }
  }

  // f(c, r, accumulator) for every pixel of the footprint whose accumulator samples within `bound` may change,
  // prefetching the next block as it goes.
  template <class F>
  void for_each_ray(const Place& pl, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf, const F& f) const {
    const size_t rays = size_t(pl.r1 - pl.r0 + 1) * size_t(pl.c1 - pl.c0 + 1);
    const size_t lines_per_ray = pf.remaining() / rays + 1;
    for (int r = pl.r0; r <= pl.r1; ++r) {
      Acc* row = img.data() + pix(r, 0);
      for (int c = pl.c0; c <= pl.c1; ++c) {
        pf.step(lines_per_ray);
        if constexpr (R::kSkips)
          if (skip && !R::may_change(bound, row[c])) continue;
        f(c, r, row[c]);
      }
    }
  }

  // The perspective path: each pixel's own ray (its principal axis, positions, slab and eye constraint) through
  // the block.
  void cast_rays(const Place& pl, const uint16_t* blk, const int32_t* stride, uint16_t bound, std::vector<Acc>& img,
                 Prefetcher& pf, uint64_t& samples) const {
    Segment seg;
    seg.block = blk;
    for_each_ray(pl, bound, img, pf, [&](int c, int r, Acc& px) {
      const Ray ray = view.ray(c, r);
      if (ray.empty) return;
      const int m = ray.m;
      int64_t ka = pl.pk_lo[m], kb = pl.pk_hi[m];
      for (int s = 0; s < 2; ++s) Clip(ray.D[s])(ray.E[s], pl.plo[ray.q[s]], pl.phi[ray.q[s]], ka, kb);
      if (ray.has_slab) Clip(ray.slab_d)(ray.slab_e, ray.slab_lo, ray.slab_hi, ka, kb);
      Clip(ray.front_d)(ray.front_e, 0, int64_t(1) << 61, ka, kb);
      if (ka > kb) return;
      seg.su = stride[ray.q[0]];
      seg.sv = stride[ray.q[1]];
      seg.sm = stride[m];
      for (int s = 0; s < 2; ++s) {
        seg.d[s] = ray.D[s];
        seg.p0[s] = ray.pos(s, ka) - (pl.o[ray.q[s]] << kFracBits);
      }
      seg.k0 = int32_t(ka - pl.o[m]);
      seg.count = int32_t(kb - ka + 1);
      samples += uint64_t(seg.count);
      R::merge(px, cast_segment<R>(seg, simd, target));
    });
  }

  // Casts every ray of the image through block b (placed at pl) into img, prefetching with pf as it goes, and
  // counts the samples; false when the block cannot change a pixel.
  bool cast_block(size_t b, const Place& pl, std::vector<Acc>& img, Prefetcher& pf, uint64_t& samples) const {
    if (!may_change(b, pl, img)) return false;
    uint16_t bound = 0;
    if constexpr (R::kSkips) bound = R::bound(bv.block_min[b], bv.block_max[b]);
    const int64_t E = bv.B + 1;
    const int32_t stride[3] = {int32_t(E * E), int32_t(E), 1};  // z fastest
    const uint16_t* blk = block(b);
    if (tri && tilt_group > 0)
      cast_tri_columns(pl, blk, stride, bound, img, pf, samples);
    else if (tri)
      cast_trilinear(pl, blk, stride, bound, img, pf, samples);
    else if (tilt_group > 0)
      cast_tilted_columns(pl, blk, stride, bound, img, pf, samples);
    else if (column)
      cast_columns(pl, blk, stride, bound, img, pf, samples);
    else if (view.perspective)
      cast_rays(pl, blk, stride, bound, img, pf, samples);
    else if (steep)
      cast_steep(pl, blk, bound, img, pf, samples);
    else
      cast_planar(pl, blk, stride, bound, img, pf, samples);
    return true;
  }

  // Trilinear sampling: each ray's samples inside the block's cells (and the slab), for every camera.
  void cast_trilinear(const Place& pl, const uint16_t* blk, const int32_t* stride, uint16_t bound,
                      std::vector<Acc>& img, Prefetcher& pf, uint64_t& samples) const {
    TriSegment seg;
    seg.block = blk;
    seg.sx = stride[0];
    seg.sy = stride[1];
    for_each_ray(pl, bound, img, pf, [&](int c, int r, Acc& px) {
      const TriRay ray = view.tri_ray(c, r);
      if (ray.empty) return;
      int64_t ja = 0, jb = ray.count - 1;
      for (int a = 0; a < 3; ++a) {
        if (view.perspective)
          Clip(ray.D[a])(ray.E[a], pl.plo[a], pl.phi[a], ja, jb);
        else
          tri_clip[a](ray.E[a], pl.plo[a], pl.phi[a], ja, jb);
      }
      if (ray.has_slab) {
        if (view.perspective)
          Clip(ray.slab_d)(ray.slab_e, ray.slab_lo, ray.slab_hi, ja, jb);
        else
          tri_slab_clip(ray.slab_e, ray.slab_lo, ray.slab_hi, ja, jb);
      }
      // The SIMD sums stay exact in 32 bits for up to 65536 samples: longer runs go in pieces.
      for (int64_t j = ja; j <= jb; j += 65536) {
        for (int a = 0; a < 3; ++a) {
          seg.d[a] = ray.D[a];
          seg.p0[a] = ray.pos(a, j) - (pl.o[a] << kFracBits);
        }
        seg.count = std::min<int64_t>(jb - j + 1, 65536);
        samples += uint64_t(seg.count);
        R::merge(px, cast_tri_segment<R>(seg, simd, target));
      }
    });
  }

  // Parallel views whose principal axis is z: the block's planes swept row by row (SteepJob). On each plane an
  // image row's samples in the block (its in-plane bounds and the slab) are the columns of an interval, found
  // exactly (RowRange over the columns), within the row's run of pixels that samples within `bound` may change.
  void cast_steep(const Place& pl, const uint16_t* blk, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
                  uint64_t& samples) const {
    thread_local std::vector<int32_t> ca, cb;
    thread_local std::vector<int64_t> base;
    thread_local std::vector<Acc*> pixels;
    const int cols = pl.c1 - pl.c0 + 1;
    const size_t count = size_t(pl.k_hi - pl.k_lo + 1);
    const size_t most = size_t(pl.r1 - pl.r0 + 1);
    ca.resize(most * count);
    cb.resize(most * count);
    base.resize(2 * most);
    pixels.resize(most);
    int32_t rows = 0;
    for (int r = pl.r0; r <= pl.r1; ++r) {
      Acc* row = img.data() + pix(r, pl.c0);
      // The row's columns from the first to the last pixel that samples within `bound` may change.
      int first = 0, last = cols - 1;
      if constexpr (R::kSkips)
        if (skip) {
          while (first <= last && !R::may_change(bound, row[first])) ++first;
          while (last >= first && !R::may_change(bound, row[last])) --last;
          if (first > last) continue;
        }
      int64_t at[2];
      for (int s = 0; s < 2; ++s) at[s] = view.pos(s, pl.c0, r, pl.k_lo);
      RowRange in_u(at[0], view.D[0], view.Ec[0], pl.lo[0], pl.hi[0]);
      RowRange in_v(at[1], view.D[1], view.Ec[1], pl.lo[1], pl.hi[1]);
      RowRange in_slab(view.S.at(pl.c0, r, pl.k_lo), view.S.d, view.S.ec, view.slab_lo, view.slab_hi);
      int32_t* a = ca.data() + size_t(rows) * count;
      int32_t* b = cb.data() + size_t(rows) * count;
      int64_t n = 0;
      for (size_t k = 0; k < count; ++k, in_u.next(), in_v.next(), in_slab.next()) {
        int64_t lo = first, hi = last;
        in_u.clamp(lo, hi);
        in_v.clamp(lo, hi);
        if (view.has_slab) in_slab.clamp(lo, hi);
        if (lo > hi) lo = 0, hi = -1;  // (bounds past the footprint do not fit 32 bits)
        a[k] = int32_t(lo);
        b[k] = int32_t(hi);
        n += hi - lo + 1;
      }
      if (n == 0) continue;
      samples += uint64_t(n);
      for (int s = 0; s < 2; ++s) base[2 * size_t(rows) + size_t(s)] = at[s] - (pl.o[s] << kFracBits);
      pixels[size_t(rows)] = row;
      ++rows;
    }
    if (rows == 0) return;
    SteepJobT<Acc> job;
    job.block = blk;
    job.edge = bv.B + 1;
    job.k0 = int32_t(pl.k_lo - pl.o[2]);
    job.count = int32_t(count);
    job.rows = rows;
    job.cols = cols;
    for (int s = 0; s < 2; ++s) job.ec[s] = view.Ec[s], job.d[s] = view.D[s];
    job.base = base.data();
    job.ca = ca.data();
    job.cb = cb.data();
    job.pixels = pixels.data();
    job.prefetch = &pf;
    if constexpr (R::kOp == Op::Sum)
      cast_steep_simd(target, job);
    else
      cast_steep_simd(target, job, R::kOp);
  }

  // Any other parallel view: each ray's segment through the block.
  void cast_planar(const Place& pl, const uint16_t* blk, const int32_t* stride, uint16_t bound, std::vector<Acc>& img,
                   Prefetcher& pf, uint64_t& samples) const {
    const int m = view.m;
    const int64_t base_lo[2] = {pl.o[view.q[0]] << kFracBits, pl.o[view.q[1]] << kFracBits};
    Segment seg;
    seg.block = blk;
    seg.su = stride[view.q[0]];
    seg.sv = stride[view.q[1]];
    seg.sm = stride[m];
    seg.d[0] = view.D[0];
    seg.d[1] = view.D[1];
    for_each_ray(pl, bound, img, pf, [&](int c, int r, Acc& px) {
      int64_t ka = pl.k_lo, kb = pl.k_hi;
      ray_range(c, r, pl.lo, pl.hi, ka, kb);
      if (ka > kb) return;
      for (int s = 0; s < 2; ++s) seg.p0[s] = view.pos(s, c, r, ka) - base_lo[s];
      seg.k0 = int32_t(ka - pl.o[m]);
      seg.count = int32_t(kb - ka + 1);
      samples += uint64_t(seg.count);
      R::merge(px, cast_segment<R>(seg, simd, target));
    });
  }
};

// dst = compose(dst, src) over n accumulators.
template <class R>
void compose_into(SimdTarget t, const typename R::Acc* src, typename R::Acc* dst, size_t n) {
  if constexpr (R::kOp == Op::Max)
    max_into(t, src, dst, n);
  else if constexpr (R::kOp == Op::Min)
    min_into(t, src, dst, n);
  else
    for (size_t i = 0; i < n; ++i) R::merge(dst[i], src[i]);
}

}  // namespace

/// One render with reducer R: the block queue, the workers, their exchange and the composition.
template <class R>
struct Render {
  using Acc = typename R::Acc;
  // Into out (pixels), or into acc (accumulators) when acc is set.
  static void run(const Engine& e, const ViewSetup& view, int nthreads, uint16_t* out, Acc* acc,
                  RenderCounters* counters, const std::atomic<bool>* cancel) {
    const Schedule& sc = e.sched_;
    const BrickedVolume& bv = e.bricks_;
    // Rotations about z (elevation 0): image columns run along z at a fixed u, rows at a fixed z (and the slab
    // distance does not depend on the row).
    const bool cell = view.sampling == Sampling::Cell;
    const bool column = cell && sc.simd && !view.perspective && view.q[1] == 2 && view.D[1] == 0 && view.Ec[1] == 0 &&
                        view.Er[0] == 0 && (!view.has_slab || view.S.er == 0);
    // Any other view whose principal axis is x or y (rows keep their u position: Er[0] is exactly 0): the tilted
    // column path, when enough rows fit one window of the kernel (else the gather kernel, per ray).
    int32_t tilt_group = 0;
    if (cell && !column && sc.simd && !view.perspective && view.q[1] == 2 && view.Er[0] == 0) {
      const int32_t g = rows_per_tilt_group(e.target_, view.Er[1]);
      if (g >= std::max(2, column_lanes(e.target_) / 4)) tilt_group = g;
    }
    // Trilinear samples on vertical sample planes (the x and y row steps are exactly 0): the trilinear column path,
    // when enough rows fit one window.
    if (!cell && sc.simd && !view.perspective && view.tri[0].er == 0 && view.tri[1].er == 0) {
      const int32_t g = rows_per_tilt_group(e.target_, view.tri[2].er);
      if (g >= std::max(2, column_lanes(e.target_) / 4)) tilt_group = g;
    }
    // Any other parallel view whose principal axis is z: the steep path, where the target has its kernel. Views
    // along z (no in-plane step from plane to plane) keep the straight-ray kernel's contiguous z loads.
    const bool along_z = view.D[0] == 0 && view.D[1] == 0;
    const bool steep =
        cell && sc.simd && !view.perspective && view.m == 2 && !along_z && bv.B >= 7 && steep_simd_supported(e.target_);
    const Traversal<R> t(bv, view, sc.skipping, sc.simd, e.target_, column, tilt_group, steep);
    const std::vector<size_t>& order = !t.skip ? e.order_plain_ : R::kOp == Op::Min ? e.order_min_ : e.order_max_;
    const size_t nb = order.size(), npix = size_t(view.width) * size_t(view.height);
    auto& pool = e.scratch_->pool<Acc>();
    // One private image per worker (stored by columns on the column path), each filled by its own thread.
    std::vector<std::vector<Acc>> partial(static_cast<size_t>(nthreads));
    std::atomic<size_t> next{0};
    // Halfway through the queue each worker publishes a copy of its image, and takes the others' copies into its
    // own as they appear: a worker's image has seen only its own blocks, so it skips less than a single worker
    // would. Every published value is one the result reaches anyway, so the image does not change. Nobody waits:
    // a copy that is not there yet is taken later. (Only where the reducer allows it and skipping is on; not for
    // images over 16 Mpixels, where the copies' memory matters more.)
    const bool exchange = R::kExchange && sc.exchange && t.skip && nthreads > 1 && npix <= (size_t(1) << 24);
    const size_t halfway = exchange ? nb / 2 : nb;
    std::vector<std::vector<Acc>> copies(static_cast<size_t>(nthreads));
    std::vector<std::atomic<bool>> published(static_cast<size_t>(nthreads));  // value-initialised: false
    // A brick file that lost pages while mapped (its reads give zeros from then on): the workers stop, and the render
    // throws below.
    const MappingWatch* watch = bv.data.watch();
    const std::atomic<bool>* lost = watch ? &watch->faulted_flag() : nullptr;
    auto work = [&](int w) {
      std::vector<Acc>& mine = partial[size_t(w)];
      mine = pool.take();
      mine.assign(npix, R::identity());
      Prefetcher pf;
      bool mine_published = false;
      std::vector<char> taken(size_t(nthreads), 0);
      taken[size_t(w)] = 1;
      int to_take = nthreads - 1;
      // The next block's skip test and prefetch run while the current block is cast; a block that failed the
      // test is not tested again.
      bool may = true;
      uint64_t samples = 0, cast = 0, skipped = 0;
      size_t i = next.fetch_add(1), n = 0;
      typename Traversal<R>::Place pl, next_pl;
      if (i < nb) pl = t.place(order[i]);
      for (; i < nb; i = n, pl = next_pl) {
        if (i >= halfway) {
          if (!mine_published) {
            copies[size_t(w)] = pool.take();
            copies[size_t(w)].assign(mine.begin(), mine.end());
            published[size_t(w)].store(true, std::memory_order_release);
            mine_published = true;
          }
          for (int o = 0; to_take > 0 && o < nthreads; ++o)
            if (!taken[size_t(o)] && published[size_t(o)].load(std::memory_order_acquire)) {
              compose_into<R>(e.target_, copies[size_t(o)].data(), mine.data(), npix);
              taken[size_t(o)] = 1;
              --to_take;
            }
        }
        n = next.fetch_add(1);
        if (n < nb) next_pl = t.place(order[n]);
        const bool next_may = n < nb && t.prefetch(order[n], next_pl, mine, pf);
        if (may && t.cast_block(order[i], pl, mine, pf, samples)) {
          ++cast;
          if (e.residency_) e.residency_->note(bv, order[i]);
        } else {
          ++skipped;
        }
        pf.finish();
        may = next_may;
        if ((cancel && cancel->load(std::memory_order_relaxed)) || (lost && lost->load(std::memory_order_relaxed))) {
          next.store(nb);
          break;
        }
      }
      if (counters) {
        counters->samples += samples;
        counters->blocks_cast += cast;
        counters->blocks_skipped += skipped;
      }
    };
    if (nthreads == 1)
      work(0);
    else
      run_workers(nthreads, work);
    // Composition of the workers' images (SIMD over contiguous runs for MIP and MinIP) and the reducer's final
    // step, into rows of the result; on the column path by groups of columns, each composed in the column layout
    // and then turned into rows.
    if (lost && lost->load()) {
      for (auto& p : partial) pool.give(std::move(p));
      watch->check();
    }
    if (cancel && cancel->load()) {
      for (auto& p : partial) pool.give(std::move(p));
      throw CancelledError("render", "cancelled");
    }
    const size_t W = size_t(view.width), H = size_t(view.height);
    Acc* first = partial[0].data();
    if (!t.column) {
      parallel_chunks(0, npix, 16384, nthreads, [&](size_t lo, size_t hi) {
        for (size_t p = 1; p < partial.size(); ++p)
          compose_into<R>(e.target_, partial[p].data() + lo, first + lo, hi - lo);
        if (acc)
          std::copy(first + lo, first + hi, acc + lo);
        else
          for (size_t i = lo; i < hi; ++i) out[i] = R::finish(first[i], t.range);
      });
    } else {
      parallel_chunks(0, W, 32, nthreads, [&](size_t c0, size_t c1) {
        for (size_t p = 1; p < partial.size(); ++p)
          compose_into<R>(e.target_, partial[p].data() + c0 * H, first + c0 * H, (c1 - c0) * H);
        for (size_t r = 0; r < H; ++r)
          for (size_t c = c0; c < c1; ++c) {
            if (acc)
              acc[r * W + c] = first[c * H + r];
            else
              out[r * W + c] = R::finish(first[c * H + r], t.range);
          }
      });
    }
    for (auto& p : partial) pool.give(std::move(p));
    for (auto& c : copies)
      if (!c.empty()) pool.give(std::move(c));
  }
};

Image Engine::render(const ViewSetup& view, int threads_now) const {
  Image img;
  img.width = view.width;
  img.height = view.height;
  img.type = info_.type;
  img.map = info_.map;
  img.raw.resize(size_t(view.width) * size_t(view.height));
  render_into(view, threads_now, img.raw.data(), nullptr, nullptr);
  return img;
}

void Engine::check_render(const ViewSetup& view, int threads_now) const {
  check_threads(threads_now);
  if (view.dims != info_.dims) throw Error("view", "made for another volume");
}

void Engine::check_file() const {
  if (const MappingWatch* w = bricks_.data.watch()) w->check();
}

void Engine::render_into(const ViewSetup& view, int threads_now, uint16_t* out, RenderCounters* counters,
                         const std::atomic<bool>* cancel) const {
  check_render(view, threads_now);
  if (!sched_.bricked) {
    const Image img = render_reference(*plain_, view);
    std::copy(img.raw.begin(), img.raw.end(), out);
    return;
  }
  // A mapped brick file is checked before the frame (so that a changed one costs no frame) and after it (a change
  // during the frame).
  check_file();
  const int nthreads = threads_now > 0 ? threads_now : threads();
  with_reducer(view.mode,
               [&](auto r) { Render<decltype(r)>::run(*this, view, nthreads, out, nullptr, counters, cancel); });
  check_file();
}

static_assert(sizeof(SumCount) == 2 * sizeof(uint64_t));

void Engine::render_partial(const ViewSetup& view, int threads_now, PartialImage& out, RenderCounters* counters,
                            const std::atomic<bool>* cancel) const {
  out.mode = view.mode;
  out.width = view.width;
  out.height = view.height;
  const size_t n = size_t(view.width) * size_t(view.height);
  out.extreme.clear();
  out.sum_count.clear();
  check_render(view, threads_now);
  if (!sched_.bricked) {
    // The reference level's pixels are its accumulators for MIP and MinIP: a finished pixel composes as well.
    if (view.mode == Mode::Aip) throw Error("engine level", "partial AIP images need a bricked level");
    out.extreme.resize(n);
    render_into(view, threads_now, out.extreme.data(), counters, cancel);
    return;
  }
  check_file();
  const int nthreads = threads_now > 0 ? threads_now : threads();
  with_reducer(view.mode, [&](auto r) {
    using R = decltype(r);
    if constexpr (std::is_same_v<R, MeanReducer>) {
      out.sum_count.resize(2 * n);
      Render<R>::run(*this, view, nthreads, nullptr, reinterpret_cast<SumCount*>(out.sum_count.data()), counters,
                     cancel);
    } else {
      out.extreme.resize(n);
      Render<R>::run(*this, view, nthreads, nullptr, out.extreme.data(), counters, cancel);
    }
  });
  check_file();
}

Image Engine::finish(const PartialImage& p) const {
  Image img;
  img.width = p.width;
  img.height = p.height;
  img.type = info_.type;
  img.map = info_.map;
  const size_t n = size_t(p.width) * size_t(p.height);
  const bool aip = p.mode == Mode::Aip;
  if ((aip ? p.sum_count.size() : p.extreme.size()) != (aip ? 2 * n : n))
    throw Error("partial image", "holds fewer values than its size needs");
  img.raw.resize(n);
  const VolumeRange range{info_.min_raw, info_.max_raw, info_.bias()};
  with_reducer(p.mode, [&](auto r) {
    using R = decltype(r);
    if constexpr (std::is_same_v<R, MeanReducer>) {
      const auto* acc = reinterpret_cast<const SumCount*>(p.sum_count.data());
      for (size_t i = 0; i < n; ++i) img.raw[i] = R::finish(acc[i], range);
    } else {
      for (size_t i = 0; i < n; ++i) img.raw[i] = R::finish(p.extreme[i], range);
    }
  });
  return img;
}

}  // namespace mipcast
