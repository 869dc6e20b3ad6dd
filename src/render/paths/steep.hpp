#pragma once
// The steep path (Path::Steep): parallel cell views whose principal axis is z; the block's planes swept row by row
// (SteepJob). On each plane an image row's samples in the block (its in-plane bounds and the slab) are the columns
// of an interval, found exactly (RowRange over the columns), within the row's run of pixels that samples within
// `bound` may change.
#include <vector>

#include "src/render/path_context.hpp"

namespace mipcast {

template <class R>
struct SteepPath {
  using Acc = typename R::Acc;
  static constexpr Path kPath = Path::Steep;
  static constexpr bool kByColumns = false;
  const PathContext<R>& x;
  explicit SteepPath(const PathContext<R>& ctx) : x(ctx) {}

  void cast(const BlockPlace& pl, const uint16_t* blk, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
            uint64_t& samples) const {
    const ViewSetup& view = x.view;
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
      Acc* row = img.data() + x.pix(r, pl.c0);
      // The row's columns from the first to the last pixel that samples within `bound` may change.
      int first = 0, last = cols - 1;
      if constexpr (R::kSkips)
        if (x.skip) {
          while (first <= last && !R::may_change(bound, row[first])) ++first;
          while (last >= first && !R::may_change(bound, row[last])) --last;
          if (first > last) continue;
        }
      int64_t at[2];
      for (int s = 0; s < 2; ++s) at[s] = view.pos(s, pl.c0, r, pl.k_lo);
      RowRange in_u = x.q.columns_in_block(0, at[0], pl.lo[0], pl.hi[0]);
      RowRange in_v = x.q.columns_in_block(1, at[1], pl.lo[1], pl.hi[1]);
      RowRange in_slab = x.q.columns_in_slab(view.S.at(pl.c0, r, pl.k_lo));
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
    job.edge = x.bv.B + 1;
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
    x.k.steep(job);
  }
};

}  // namespace mipcast
