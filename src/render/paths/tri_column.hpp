#pragma once
// The trilinear column path (Path::TriColumn): parallel trilinear views whose sample planes are vertical (the x and y
// row steps are exactly 0, docs/geometry.md). The rows of an image column share each sample's x and y, so on each
// sample the rows take their z neighbours from one window of four z lines, like the tilted column path's planes.
// Which samples of the column lie within the block's x and y cells is an interval; which rows have a sample within
// its z cells (and the slab), an interval per sample found exactly.
#include <algorithm>
#include <vector>

#include "src/render/path_context.hpp"

namespace mipcast {

template <class R>
struct TriColumnPath {
  using Acc = typename R::Acc;
  static constexpr Path kPath = Path::TriColumn;
  static constexpr bool kByColumns = true;
  const PathContext<R>& x;
  int32_t group;  // rows per group of the kernel's window (rows_per_tilt_group)

  explicit TriColumnPath(const PathContext<R>& ctx)
      : x(ctx), group(rows_per_tilt_group(ctx.target, ctx.view.tri[2].er)) {}

  void cast(const BlockPlace& pl, const uint16_t* block, uint16_t bound, std::vector<Acc>& img, Prefetcher& pf,
            uint64_t& samples) const {
    const ViewSetup& view = x.view;
    constexpr int64_t kMaxSamples = 16384;  // per job: the kernels' 32-bit lane sums stay exact
    thread_local std::vector<int32_t> ra, rb;
    TriColumnJobT<Acc> job;
    job.block = block;
    job.sx = x.stride[0];
    job.sy = x.stride[1];
    job.dx = view.tri[0].d;
    job.dy = view.tri[1].d;
    job.dv_row = view.tri[2].er;
    job.dv_plane = view.tri[2].d;
    job.group = group;
    job.skip = x.skip;
    job.bound = bound;
    job.prefetch = &pf;
    const int64_t base[3] = {pl.o[0] << kFracBits, pl.o[1] << kFracBits, pl.o[2] << kFracBits};
    const Linear &X = view.tri[0], &Y = view.tri[1], &Z = view.tri[2], &S = view.tri_slab;
    for (int c = pl.c0; c <= pl.c1; ++c) {
      int64_t ja = 0, jb = view.tri_count - 1;
      x.q.tri_column_samples(c, pl.plo, pl.phi, ja, jb);
      job.prefetch_lines = int32_t(pf.remaining() / size_t(pl.c1 - c + 1) + 1);
      for (int64_t j0 = ja; j0 <= jb; j0 += kMaxSamples) {
        const size_t count = size_t(std::min(jb - j0 + 1, kMaxSamples));
        int64_t rmin, n;
        const int rows =
            column_rows(pl, view.has_slab, x.q.rows_in_block(Z.e + c * Z.ec + j0 * Z.d, pl.plo[2], pl.phi[2]),
                        x.q.rows_in_slab(S.e + c * S.ec + j0 * S.d), count, ra, rb, rmin, n);
        if (rows == 0) continue;
        Acc* column_pixels = img.data() + x.pix(int(rmin), c);
        if constexpr (R::kSkips)
          if (x.skip && !any_may_change<R>(bound, column_pixels, size_t(rows))) continue;
        job.ra = ra.data();
        job.rb = rb.data();
        job.rows = rows;
        job.count = int32_t(count);
        job.pixels = column_pixels;
        job.px = X.e + c * X.ec + j0 * X.d - base[0];
        job.py = Y.e + c * Y.ec + j0 * Y.d - base[1];
        job.pv = Z.e + c * Z.ec + j0 * Z.d + rmin * Z.er - base[2];
        samples += uint64_t(n);
        x.k.tri_column(job);
      }
    }
  }
};

}  // namespace mipcast
