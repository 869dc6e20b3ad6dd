// The reference renderer against an independent double-precision evaluation of docs/geometry.md.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/sampling.hpp"
#include "test_util.hpp"

using namespace mipcast;

namespace {

// Straight from the definition: ray X(s) = a r + b u + s f, crossings with the voxel planes of the principal
// axis, exact real bilinear interpolation. Validity uses the same rule on the real positions.
Image render_double(const Volume& v, const ViewSetup& view) {
  Image img = blank_image(v, view.width, view.height);
  const Camera& cam = view.cam;
  Vec3 C;
  for (int a = 0; a < 3; ++a) C[a] = (v.dims[a] - 1) * v.spacing[a] / 2.0;
  const int m = view.m, qu = view.q[0], qv = view.q[1];
  for (int r = 0; r < view.height; ++r)
    for (int c = 0; c < view.width; ++c) {
      const double a = (c + 0.5 - view.width / 2.0) * view.pixel, b = (view.height / 2.0 - r - 0.5) * view.pixel;
      double best = v.min_raw;
      for (int64_t k = 0; k < v.dims[m]; ++k) {
        const double Om = a * cam.r[m] + b * cam.u[m];
        const double s = (k * v.spacing[m] - C[m] - Om) / cam.f[m];
        double idx[2];
        bool ok = true;
        for (int t = 0; t < 2; ++t) {
          const int q = view.q[t];
          idx[t] = (a * cam.r[q] + b * cam.u[q] + s * cam.f[q] + C[q]) / v.spacing[q];
          if (idx[t] < -1e-9 || idx[t] > v.dims[q] - 1 + 1e-9) ok = false;
          idx[t] = std::clamp(idx[t], 0.0, double(v.dims[q] - 1));
        }
        if (!ok) continue;
        const int64_t iu = std::min<int64_t>(int64_t(idx[0]), v.dims[qu] - 2);
        const int64_t iv = std::min<int64_t>(int64_t(idx[1]), v.dims[qv] - 2);
        const double wu = idx[0] - iu, wv = idx[1] - iv;
        int64_t p[3];
        auto vox = [&](int64_t x, int64_t y) {
          p[m] = k;
          p[qu] = x;
          p[qv] = y;
          return double(v.at(p[0], p[1], p[2]));
        };
        const double val = (1 - wv) * ((1 - wu) * vox(iu, iv) + wu * vox(iu + 1, iv)) +
                           wv * ((1 - wu) * vox(iu, iv + 1) + wu * vox(iu + 1, iv + 1));
        best = std::max(best, val);
      }
      img.at(c, r) = uint16_t(std::lround(best));
    }
  return img;
}

}  // namespace

TEST(Sampling, BilinearWithinOneUnitOfExact) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> val(0, 65535);
  std::uniform_int_distribution<int64_t> frac(0, (int64_t(1) << kFracBits) - 1);
  for (int i = 0; i < 200000; ++i) {
    const uint16_t v[4] = {uint16_t(val(rng)), uint16_t(val(rng)), uint16_t(val(rng)), uint16_t(val(rng))};
    const int64_t pu = frac(rng), pv = frac(rng);
    const double wu = std::ldexp(double(pu), -kFracBits), wv = std::ldexp(double(pv), -kFracBits);
    const double exact = (1 - wv) * ((1 - wu) * v[0] + wu * v[1]) + wv * ((1 - wu) * v[2] + wu * v[3]);
    const uint16_t got = bilinear(v[0], v[1], v[2], v[3], weight_of(pu), weight_of(pv));
    ASSERT_LE(std::abs(got - exact), 1.0)
        << v[0] << " " << v[1] << " " << v[2] << " " << v[3] << " " << wu << " " << wv;
  }
  EXPECT_EQ(bilinear(65535, 65535, 65535, 65535, 0.999999f, 0.999999f), 65535);
  EXPECT_EQ(bilinear(0, 65535, 0, 65535, 0.0f, 0.5f), 0);
}

TEST(Reference, MatchesDoublePrecisionDefinition) {
  // A smooth phantom keeps position rounding (2^-32 voxel) far below one unit.
  const Volume v = make_phantom({37, 29, 23}, {0.9, 1.1, 1.6});
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> az(-360, 360), el(-90, 90), zoom(0.6, 2.5);
  std::uniform_int_distribution<int> size(9, 48);
  for (int i = 0; i < 40; ++i) {
    ViewParams p;
    p.azimuth = az(rng);
    p.elevation = el(rng);
    p.zoom = zoom(rng);
    p.width = size(rng);
    p.height = size(rng);
    const ViewSetup view = make_view(v.dims, v.spacing, p);
    const Image ref = render_reference(v, view);
    const Image dbl = render_double(v, view);
    for (size_t k = 0; k < ref.raw.size(); ++k)
      ASSERT_LE(std::abs(int(ref.raw[k]) - int(dbl.raw[k])), 1)
          << "view " << i << " az " << p.azimuth << " el " << p.elevation << " pixel " << k;
  }
}

TEST(Reference, EmptyPixelsGetVolumeMinimum) {
  const Volume v = make_phantom({16, 16, 16});
  ViewParams p;
  p.zoom = 0.25;  // the volume covers the image centre only
  p.width = p.height = 32;
  const Image img = render_reference(v, make_view(v.dims, v.spacing, p));
  EXPECT_EQ(img.raw[0], v.min_raw);
  EXPECT_GT(img.raw[16 * 32 + 16], v.min_raw);
}
