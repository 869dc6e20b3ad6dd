// Sub-blocks of the bricks and their value ranges (subcells.hpp).
#include "src/render/subcells.hpp"

#include <algorithm>
#include <array>

#include "src/util/parallel.hpp"

namespace mipcast {

Subcells make_subcells(const BrickedVolume& bv, int threads, const std::function<void(size_t)>& done) {
  Subcells s;
  const int B = bv.B, E = B + 1;
  s.n = (B + kSub - 1) / kSub;
  const size_t per = size_t(s.n) * size_t(s.n) * size_t(s.n);
  const size_t nb = size_t(bv.nblocks[0] * bv.nblocks[1] * bv.nblocks[2]);
  s.lo.assign(nb * per, 65535);
  s.hi.assign(nb * per, 0);
  const std::vector<size_t> stored = bv.stored();
  parallel_chunks(0, stored.size(), 8, threads, [&](size_t from, size_t to) {
    for (size_t i = from; i < to; ++i) {
      const size_t b = stored[i];
      const std::array<int64_t, 3> bi = bv.grid(b);
      int64_t top[3];  // the block's last voxel within the volume, local
      for (int a = 0; a < 3; ++a) top[a] = std::min<int64_t>(B, bv.dims[size_t(a)] - 1 - bi[a] * B);
      const uint16_t* blk = bv.block(b);
      for (int cx = 0; cx < s.n; ++cx)
        for (int cy = 0; cy < s.n; ++cy)
          for (int cz = 0; cz < s.n; ++cz) {
            uint16_t lo = 65535, hi = 0;
            for (int64_t x = cx * kSub; x <= std::min<int64_t>(cx * kSub + kSub, top[0]); ++x)
              for (int64_t y = cy * kSub; y <= std::min<int64_t>(cy * kSub + kSub, top[1]); ++y) {
                const uint16_t* line = blk + (x * E + y) * E;
                for (int64_t z = cz * kSub; z <= std::min<int64_t>(cz * kSub + kSub, top[2]); ++z) {
                  lo = std::min(lo, line[z]);
                  hi = std::max(hi, line[z]);
                }
              }
            const size_t at = b * per + (size_t(cx) * size_t(s.n) + size_t(cy)) * size_t(s.n) + size_t(cz);
            s.lo[at] = lo;
            s.hi[at] = hi;
          }
      if (done) done(b);
    }
  });
  return s;
}

}  // namespace mipcast
