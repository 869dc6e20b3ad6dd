#pragma once
// Internal: what every path of the engine (src/render/paths/) is given for one render, and the pieces several paths
// share. A path is a class template on the reducer R with
//   static constexpr Path kPath;         // its name in the schedule
//   static constexpr bool kByColumns;    // its working images are stored by columns
//   explicit P(const PathContext<R>&);   // the job set-up that depends only on the view
//   void cast(const BlockPlace&, const uint16_t* block, uint16_t bound, std::vector<Acc>& image, Prefetcher&,
//             uint64_t& samples) const;  // every sample of the view in one block (non-empty place) into the image
// The traversal (engine.cpp) knows paths only through this interface; choose_path (paths.hpp) says which one serves
// a view.
#include <algorithm>
#include <climits>
#include <cstdint>
#include <vector>

#include "mipcast/geometry.hpp"
#include "src/render/bricks.hpp"
#include "src/render/reducer.hpp"
#include "src/render/segment.hpp"
#include "src/render/view_queries.hpp"

namespace mipcast {

template <class R>
struct PathContext {
  using Acc = typename R::Acc;
  const BrickedVolume& bv;
  const ViewQueries& q;
  const ViewSetup& view;
  bool skip;  // skipping on, and the reducer skips
  SimdTarget target;
  const KernelsOf<R>& k;  // the target's SIMD kernels, or their scalar oracles
  bool by_columns;        // the working images are stored by columns
  int32_t stride[3];

  PathContext(const BrickedVolume& b, const ViewQueries& vq, bool skip_, bool simd_, SimdTarget t, bool columns)
      : bv(b),
        q(vq),
        view(vq.view()),
        skip(skip_ && R::kSkips),
        target(t),
        k(simd_ ? simd_kernels<R>(t) : scalar_kernels<R>()),
        by_columns(columns),
        stride{int32_t((b.B + 1) * (b.B + 1)), int32_t(b.B + 1), 1} {}  // z fastest

  /// Index of pixel (r, c) in a working image.
  size_t pix(int r, int c) const {
    return by_columns ? size_t(c) * size_t(view.height) + size_t(r) : size_t(r) * size_t(view.width) + size_t(c);
  }

  /// f(c, r, accumulator) for every pixel of the footprint whose accumulator samples within `bound` may change,
  /// prefetching the next block as it goes (images stored by rows).
  template <class F>
  void for_each_ray(const BlockPlace& pl, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf, const F& f) const {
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
};

/// Whether samples within `bound` can change some accumulator of a run (skipping reducers).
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

/// The column and tilted paths' jobs: the fields every job of a block shares.
template <class R>
void start_column_job(const PathContext<R>& x, ColumnJobBase<typename R::Acc>& job, const uint16_t* block,
                      uint16_t bound, Prefetcher& pf) {
  job.block = block;
  job.su = x.stride[x.view.q[0]];
  job.sm = x.stride[x.view.m];
  job.du = x.view.D[0];
  job.skip = x.skip;
  job.bound = bound;
  job.prefetch = &pf;
}

/// Image column c's planes in the block, ka..kb, from its fixed u position (false: none); gives the job the
/// column's share of the next block's prefetch.
template <class R>
bool column_job_planes(const PathContext<R>& x, const BlockPlace& pl, int c, const Prefetcher& pf,
                       ColumnJobBase<typename R::Acc>& job, int64_t& ka, int64_t& kb) {
  job.prefetch_lines = int32_t(pf.remaining() / size_t(pl.c1 - c + 1) + 1);
  ka = pl.k_lo, kb = pl.k_hi;
  x.q.column_planes(c, pl.lo[0], pl.hi[0], ka, kb);
  return ka <= kb;
}

/// The job of image column c over planes ka..kb, into the accumulators from `pixels` on.
template <class R>
void place_column_job(const PathContext<R>& x, ColumnJobBase<typename R::Acc>& job, const BlockPlace& pl, int c,
                      typename R::Acc* pixels, int64_t ka, int64_t kb) {
  const ViewSetup& v = x.view;
  job.pixels = pixels;
  job.pu = v.E[0] + c * v.Ec[0] + ka * v.D[0] - (int64_t(pl.o[v.q[0]]) << kFracBits);
  job.k0 = int32_t(ka - pl.o[v.m]);
  job.count = int32_t(kb - ka + 1);
}

/// The rows of an image column that have a sample on each of `count` planes (or trilinear samples) in turn: those
/// of the footprint within the block's row range and, with a slab, the slab's. ra[i]..rb[i] come back relative to
/// the first row with any sample, rmin; n counts the samples. Returns the number of rows from rmin to the last one
/// with a sample (0: none).
inline int column_rows(const BlockPlace& pl, bool has_slab, RowRange in_block, RowRange in_slab, size_t count,
                       std::vector<int32_t>& ra, std::vector<int32_t>& rb, int64_t& rmin, int64_t& n) {
  ra.resize(count);
  rb.resize(count);
  int32_t* a = ra.data();
  int32_t* b = rb.data();
  // The intervals first, then their extent and size (kept out of the stepping loop, whose state then stays in
  // registers).
  for (size_t i = 0; i < count; ++i, in_block.next(), in_slab.next()) {
    int64_t lo = pl.r0, hi = pl.r1;
    in_block.clamp(lo, hi);
    if (has_slab) in_slab.clamp(lo, hi);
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

}  // namespace mipcast
