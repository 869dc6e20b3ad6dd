#pragma once
// Internal: the double-precision trilinear rays of render_accurate (reference.hpp), shared with the volume
// rendering truth (render_vrt_accurate).
#include <cstdint>
#include <functional>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Pixel (c, r)'s ray in double: origin and unit direction in mm, the distance of its first sample, the perspective
/// direction's length before normalising (1 for parallel views), and its number of candidate samples.
struct AccurateRay {
  Vec3 o{}, w{};
  double t0 = 0, len = 1;
  int64_t count = 0;
};
AccurateRay accurate_ray(const ViewSetup& view, int c, int r);
/// Sample j's continuous index `idx`; false when it lies outside the view's box or slab.
bool accurate_sample(const ViewSetup& view, const AccurateRay& ray, int64_t j, double* idx);
/// The trilinear interpolation in double of the raw values at a continuous index inside the volume.
double accurate_value(const Volume& vol, const double* idx);
/// pixel(c, r) for every pixel, rows on opt.threads workers, opt.progress told the fraction of rows done.
void accurate_rows(const ViewSetup& view, const AccurateOptions& opt, const std::function<void(int c, int r)>& pixel);

MIPCAST_INTERNAL_END
}  // namespace mipcast
