#pragma once
// The column path (Path::Column): views whose image columns run along z at a fixed in-plane u (rotations about z at
// elevation 0). Rows have a fixed z position (independent of column and plane), columns a fixed u range of planes
// (and, with a slab, a fixed range of planes: the slab distance does not depend on the row).
#include <vector>

#include "src/render/path_context.hpp"

namespace mipcast {

template <class R>
struct ColumnPath {
  using Acc = typename R::Acc;
  static constexpr Path kPath = Path::Column;
  static constexpr bool kByColumns = true;
  const PathContext<R>& x;
  explicit ColumnPath(const PathContext<R>& ctx) : x(ctx) {}

  void cast(const BlockPlace& pl, const uint16_t* block, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
            uint64_t& samples) const {
    const ViewSetup& view = x.view;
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
    start_column_job(x, job, block, bound, pf);
    job.rows = rows;
    job.iv = iv.data();
    job.wv = wv.data();
    for (int c = pl.c0; c <= pl.c1; ++c) {
      int64_t ka, kb;
      if (!column_job_planes(x, pl, c, pf, job, ka, kb)) continue;
      if (view.has_slab) x.q.slab_planes(view.S.e + c * view.S.ec, ka, kb);
      if (ka > kb) continue;
      Acc* column_pixels = img.data() + x.pix(ra, c);
      if constexpr (R::kSkips)
        if (x.skip && !any_may_change<R>(bound, column_pixels, size_t(rows))) continue;
      place_column_job(x, job, pl, c, column_pixels, ka, kb);
      samples += uint64_t(rows) * uint64_t(job.count);
      x.k.column(job);
    }
  }
};

}  // namespace mipcast
