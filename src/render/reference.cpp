#include "mipcast/reference.hpp"

#include <algorithm>

#include "mipcast/sampling.hpp"
#include "src/render/reducer.hpp"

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

namespace {

// Every plane of every pixel's ray, each sample tested with Ray::exists and reduced with R.
template <class R>
Image render_with(const Volume& vol, const ViewSetup& view) {
  Image img = blank_image(vol, view.width, view.height);
  const VolumeRange range{vol.min_raw, vol.max_raw, vol.bias()};
  for (int r = 0; r < view.height; ++r) {
    for (int c = 0; c < view.width; ++c) {
      const Ray ray = view.ray(c, r);
      const int m = ray.m, qu = ray.q[0], qv = ray.q[1];
      typename R::Acc acc = R::identity();
      for (int64_t k = 0; k < vol.dims[m]; ++k) {
        if (!ray.exists(k)) continue;
        const int64_t pu = ray.pos(0, k), pv = ray.pos(1, k);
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
        R::add(acc,
               bilinear(voxel(iu, iv), voxel(iu1, iv), voxel(iu, iv1), voxel(iu1, iv1), weight_of(pu), weight_of(pv)));
      }
      img.at(c, r) = R::finish(acc, range);
    }
  }
  return img;
}

}  // namespace

Image render_reference(const Volume& vol, const ViewSetup& view) {
  return with_reducer(view.mode, [&](auto reducer) { return render_with<decltype(reducer)>(vol, view); });
}

}  // namespace mipcast
