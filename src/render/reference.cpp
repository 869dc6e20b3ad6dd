#include "mipcast/reference.hpp"

#include <algorithm>

#include "mipcast/sampling.hpp"

namespace mipcast {

Image blank_image(const Volume& v, int width, int height) {
  Image img;
  img.width = width;
  img.height = height;
  img.type = v.type;
  img.map = v.map;
  img.raw.assign(size_t(width) * size_t(height), v.min_raw);
  return img;
}

Image render_reference(const Volume& vol, const ViewSetup& view) {
  Image img = blank_image(vol, view.width, view.height);
  const int m = view.m, qu = view.q[0], qv = view.q[1];
  for (int r = 0; r < view.height; ++r) {
    for (int c = 0; c < view.width; ++c) {
      uint16_t best = vol.min_raw;
      for (int64_t k = 0; k < view.n_m; ++k) {
        const int64_t pu = view.pos(0, c, r, k), pv = view.pos(1, c, r, k);
        if (pu < 0 || pu > view.lim[0] || pv < 0 || pv > view.lim[1]) continue;
        const int64_t iu = pu >> kFracBits, iv = pv >> kFracBits;
        // At the upper edge the weight is 0, so the clamped neighbour does not contribute.
        const int64_t iu1 = std::min(iu + 1, vol.dims[qu] - 1), iv1 = std::min(iv + 1, vol.dims[qv] - 1);
        int64_t idx[3];
        auto voxel = [&](int64_t a, int64_t b) {
          idx[m] = k;
          idx[qu] = a;
          idx[qv] = b;
          return vol.at(idx[0], idx[1], idx[2]);
        };
        const uint16_t s =
            bilinear(voxel(iu, iv), voxel(iu1, iv), voxel(iu, iv1), voxel(iu1, iv1), weight_of(pu), weight_of(pv));
        best = std::max(best, s);
      }
      img.at(c, r) = best;
    }
  }
  return img;
}

}  // namespace mipcast
