#include "mipcast/reference.hpp"

#include <tbb/info.h>

#include <algorithm>
#include <cmath>
#include <mutex>

#include "mipcast/error.hpp"
#include "mipcast/sampling.hpp"
#include "mipcast/schedule.hpp"
#include "src/render/accurate.hpp"
#include "src/render/reducer.hpp"
#include "src/util/parallel.hpp"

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

// Trilinear sampling: every sample of every pixel's ray, tested with TriRay::exists and reduced with R.
template <class R>
Image render_trilinear(const Volume& vol, const ViewSetup& view) {
  Image img = blank_image(vol, view.width, view.height);
  const VolumeRange range{vol.min_raw, vol.max_raw, vol.bias()};
  for (int r = 0; r < view.height; ++r) {
    for (int c = 0; c < view.width; ++c) {
      const TriRay ray = view.tri_ray(c, r);
      typename R::Acc acc = R::identity();
      for (int64_t j = 0; j < ray.count; ++j) {
        if (!ray.exists(j)) continue;
        int64_t i0[3], i1[3];
        float w[3];
        for (int a = 0; a < 3; ++a) {
          const int64_t p = ray.pos(a, j);
          i0[a] = p >> kFracBits;
          // At the upper edge the weight is 0, so the clamped neighbour does not contribute.
          i1[a] = std::min(i0[a] + 1, vol.dims[a] - 1);
          w[a] = weight_of(p);
        }
        uint16_t v[2][2][2];
        for (int x = 0; x < 2; ++x)
          for (int y = 0; y < 2; ++y)
            for (int z = 0; z < 2; ++z) v[x][y][z] = vol.at(x ? i1[0] : i0[0], y ? i1[1] : i0[1], z ? i1[2] : i0[2]);
        R::add(acc, trilinear(v, w[0], w[1], w[2]));
      }
      img.at(c, r) = R::finish(acc, range);
    }
  }
  return img;
}

}  // namespace

Image render_reference(const Volume& vol, const ViewSetup& view) {
  return with_reducer(view.mode, [&](auto reducer) {
    using R = decltype(reducer);
    return view.sampling == Sampling::Trilinear ? render_trilinear<R>(vol, view) : render_with<R>(vol, view);
  });
}

double accurate_value(const Volume& vol, const double* idx) {
  int64_t i0[3];
  double w[3];
  for (int a = 0; a < 3; ++a) {
    i0[a] = std::min(int64_t(std::floor(idx[a])), vol.dims[a] - 1);
    w[a] = idx[a] - double(i0[a]);
  }
  double s = 0;
  for (int corner = 0; corner < 8; ++corner) {
    double weight = 1;
    int64_t i[3];
    for (int a = 0; a < 3; ++a) {
      const bool up = (corner >> a) & 1;
      i[a] = std::min(i0[a] + (up ? 1 : 0), vol.dims[a] - 1);
      weight *= up ? w[a] : 1 - w[a];
    }
    if (weight != 0) s += weight * double(vol.at(i[0], i[1], i[2]));
  }
  return s;
}

AccurateRay accurate_ray(const ViewSetup& view, int c, int r) {
  // The ray's origin and unit direction in mm, and the distances t of its samples (as in tri_ray, in double).
  const Camera& cam = view.cam;
  const double R = std::sqrt(view.C[0] * view.C[0] + view.C[1] * view.C[1] + view.C[2] * view.C[2]);
  AccurateRay ray;
  double first = 0, phase = 0;
  if (!view.perspective) {
    const double a = (c + 0.5 - view.width / 2.0) * view.pixel, b = (view.height / 2.0 - r - 0.5) * view.pixel;
    for (int x = 0; x < 3; ++x) ray.o[x] = a * cam.r[x] + b * cam.u[x], ray.w[x] = cam.f[x];
    // The row's phase (docs/geometry.md): the samples of an image column share x and y when |e| <= 45.
    const double kappa = std::abs(cam.f[2]) <= std::abs(cam.u[2]) ? -cam.f[2] / cam.u[2] : 0.0;
    phase = r * view.pixel * kappa;
    first = -std::ceil((R + std::abs(phase)) / view.step + 0.5);
  } else {
    const double a = (c + 0.5 - view.width / 2.0) * view.tan_pixel, b = (view.height / 2.0 - r - 0.5) * view.tan_pixel;
    for (int x = 0; x < 3; ++x) ray.o[x] = view.eye[x], ray.w[x] = cam.f[x] + a * cam.r[x] + b * cam.u[x];
    ray.len = std::sqrt(ray.w[0] * ray.w[0] + ray.w[1] * ray.w[1] + ray.w[2] * ray.w[2]);
    for (double& x : ray.w) x /= ray.len;
    first = std::max(0.0, std::floor((view.eye_distance - R) / view.step - 0.5));
  }
  ray.t0 = (first + 0.5) * view.step + phase;
  ray.count = int64_t(std::ceil(2 * (R + std::abs(phase)) / view.step)) + 3;
  return ray;
}

bool accurate_sample(const ViewSetup& view, const AccurateRay& ray, int64_t j, double* idx) {
  const double t = ray.t0 + double(j) * view.step;
  if (view.has_slab) {
    const double slab_lo = std::ldexp(double(view.slab_lo), -kFracBits),
                 slab_hi = std::ldexp(double(view.slab_hi), -kFracBits);
    const double along = view.perspective ? t / ray.len - view.eye_distance : t;
    if (along < slab_lo || along > slab_hi) return false;
  }
  bool inside = true;
  for (int a = 0; a < 3; ++a) {
    idx[a] = (ray.o[a] + t * ray.w[a] + view.C[a]) / view.spacing[a];
    inside = inside && idx[a] >= double(view.box.lo[a]) && idx[a] <= double(view.box.hi[a]);
  }
  return inside;
}

void accurate_rows(const ViewSetup& view, const AccurateOptions& opt, const std::function<void(int c, int r)>& pixel) {
  check_threads(opt.threads);
  // Rows on the workers; each pixel is written by one of them only.
  std::mutex progress_mutex;
  size_t rows_done = 0;
  parallel_chunks(0, size_t(view.height), 1, opt.threads > 0 ? opt.threads : tbb::info::default_concurrency(),
                  [&](size_t lo, size_t hi) {
                    for (size_t r = lo; r < hi; ++r)
                      for (int c = 0; c < view.width; ++c) pixel(c, int(r));
                    if (!opt.progress) return;
                    const std::lock_guard<std::mutex> lock(progress_mutex);
                    rows_done += hi - lo;
                    opt.progress(double(rows_done) / double(view.height));
                  });
}

std::vector<double> render_accurate(const Volume& vol, const ViewSetup& view, const AccurateOptions& opt) {
  if (view.sampling != Sampling::Trilinear) throw Error("sampling", "the accurate renderer samples trilinearly");
  check_threads(opt.threads);
  const double empty = view.mode == Mode::MinIp ? vol.max_raw : vol.min_raw;
  std::vector<double> out(size_t(view.width) * size_t(view.height), empty);
  accurate_rows(view, opt, [&](int c, int r) {
    const AccurateRay ray = accurate_ray(view, c, r);
    double best = view.mode == Mode::MinIp ? 1e300 : -1e300, sum = 0;
    int64_t n = 0;
    for (int64_t j = 0; j < ray.count; ++j) {
      double idx[3];
      if (!accurate_sample(view, ray, j, idx)) continue;
      const double v = accurate_value(vol, idx);
      best = view.mode == Mode::MinIp ? std::min(best, v) : std::max(best, v);
      sum += v;
      ++n;
    }
    if (n == 0) return;
    out[size_t(r) * size_t(view.width) + size_t(c)] = view.mode == Mode::Aip ? sum / double(n) : best;
  });
  return out;
}

}  // namespace mipcast
