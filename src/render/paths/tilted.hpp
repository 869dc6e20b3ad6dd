#pragma once
// The tilted column path (Path::Tilted): parallel cell views whose principal axis is x or y, at any elevation (rows
// keep their u position: Er[0] is exactly 0). On each plane the rows of a column sample one pair of z lines; which
// rows have samples on a plane (z within the block, slab) is an interval found exactly, or tested per lane.
#include <cstdlib>
#include <vector>

#include "src/render/path_context.hpp"

namespace mipcast {

template <class R>
struct TiltedPath {
  using Acc = typename R::Acc;
  static constexpr Path kPath = Path::Tilted;
  static constexpr bool kByColumns = true;
  const PathContext<R>& x;
  int32_t group;  // rows per group of the kernel's window (rows_per_tilt_group)
  // The kernels test which rows have samples on their positions (TiltJobT::lane_bounds): without a slab, and when a
  // row's z over a block's planes stays within 256 voxels of the block's (z moves at most ceil(|D[1]|) voxels per
  // plane, over at most B + 1 planes).
  bool lane_bounds = false;

  explicit TiltedPath(const PathContext<R>& ctx) : x(ctx), group(rows_per_tilt_group(ctx.target, ctx.view.Er[1])) {
    const ViewSetup& v = ctx.view;
    if (!v.has_slab && v.Er[1] != 0) {
      const int64_t move = (std::abs(v.D[1]) >> kFracBits) + 1;
      lane_bounds = (ctx.bv.B + 1) * (move + 2) + 2 < 256;
    }
  }

  void cast(const BlockPlace& pl, const uint16_t* block, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
            uint64_t& samples) const {
    const ViewSetup& view = x.view;
    thread_local std::vector<int32_t> ra, rb;
    const int64_t vbase = int64_t(pl.o[view.q[1]]) << kFracBits;
    TiltJobT<Acc> job;
    start_column_job(x, job, block, bound, pf);
    job.dv_row = view.Er[1];
    job.dv_plane = view.D[1];
    job.group = group;
    const int64_t lo = pl.lo[1] - vbase, hi = pl.hi[1] - vbase;  // the block's z cells, local
    job.lane_bounds = lane_bounds;
    job.lo8 = uint32_t(lo >> 8);
    job.hi8 = uint32_t(hi >> 8);
    job.hi_low = uint32_t(hi & 255);
    int64_t counted = 0;
    job.counted = &counted;
    for (int c = pl.c0; c <= pl.c1; ++c) {
      int64_t ka, kb;
      if (!column_job_planes(x, pl, c, pf, job, ka, kb)) continue;
      const int64_t base = view.E[1] + c * view.Ec[1];
      int64_t rmin, rows, n = 0;  // n: the samples, counted here with row intervals, by the kernel with lane bounds
      if (lane_bounds) {
        // The rows whose z positions over planes ka..kb reach the block's z cells (a few may have no sample there):
        // each bound of a plane's rows is monotone in the plane, so the first and the last plane give them.
        int64_t a0 = INT32_MIN, b0 = INT32_MAX, a1 = INT32_MIN, b1 = INT32_MAX;
        x.q.rows_in_block(base + ka * view.D[1], pl.lo[1], pl.hi[1]).clamp(a0, b0);
        x.q.rows_in_block(base + kb * view.D[1], pl.lo[1], pl.hi[1]).clamp(a1, b1);
        rmin = std::max<int64_t>(pl.r0, std::min(a0, a1));
        rows = std::min<int64_t>(pl.r1, std::max(b0, b1)) - rmin + 1;
      } else {
        rows = column_rows(pl, view.has_slab, x.q.rows_in_block(base + ka * view.D[1], pl.lo[1], pl.hi[1]),
                           x.q.rows_in_slab(view.S.e + c * view.S.ec + ka * view.S.d), size_t(kb - ka + 1), ra, rb,
                           rmin, n);
        job.ra = ra.data();
        job.rb = rb.data();
      }
      if (rows <= 0) continue;
      Acc* column_pixels = img.data() + x.pix(int(rmin), c);
      if constexpr (R::kSkips)
        if (x.skip && !any_may_change<R>(bound, column_pixels, size_t(rows))) continue;
      job.rows = int32_t(rows);
      place_column_job(x, job, pl, c, column_pixels, ka, kb);
      job.pv = base + ka * view.D[1] + rmin * view.Er[1] - vbase;
      samples += uint64_t(n);
      x.k.tilt(job);
    }
    samples += uint64_t(counted);
  }
};

}  // namespace mipcast
