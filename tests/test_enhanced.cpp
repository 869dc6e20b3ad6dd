// The depth-enhanced projections (DMIP, LMIP, MIDA): the engine gives the reference's bits over random views (cell and
// trilinear, parallel and perspective, slabs and crops), parameters, SIMD targets, block sizes and thread counts; each
// definition does what docs/geometry.md says on volumes built for it; bad parameters are refused by name.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>

#include "mipcast/enhanced.hpp"
#include "mipcast/error.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/schedule.hpp"
#include "mipcast/vrt.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::describe;

namespace {

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

std::vector<ViewParams> sampled_views(const Volume& v, int n, uint32_t seed) {
  auto views = test::random_views(v.dims, v.spacing, Mode::Mip, n, seed);
  for (size_t i = 0; i < views.size(); ++i)
    if (i % 3 == 1) {
      views[i].sampling = Sampling::Trilinear;
      views[i].oversample = 1 + int(i % 2);
    }
  return views;
}

// A volume along x with the given values on its centre line (y = z = 2) and `floor` elsewhere; a view along +x or -x
// sees them front to back in one order or the other.
Volume line_volume(const std::vector<uint16_t>& values, uint16_t floor) {
  Volume v;
  v.dims = {int64_t(values.size()), 5, 5};
  v.spacing = {1, 1, 1};
  v.allocate("volume");
  for (int64_t z = 0; z < 5; ++z)
    for (int64_t y = 0; y < 5; ++y)
      for (int64_t x = 0; x < v.dims[0]; ++x) v.raw[v.index(x, y, z)] = y == 2 && z == 2 ? values[size_t(x)] : floor;
  v.update_range();
  return v;
}

// The view along x (forward +x when `forward`), 5x5 pixels of 1 mm: the centre pixel's ray runs along the line.
ViewParams along_x(const Renderer& r, bool forward) {
  for (double az : {0.0, 90.0, 180.0, 270.0}) {
    ViewParams p;
    p.azimuth = az;
    p.width = p.height = 5;
    p.pixel_size = 1;
    const View view = r.view(p);
    if (std::abs(view.setup().cam.f[0] - (forward ? 1 : -1)) < 1e-9) return p;
  }
  ADD_FAILURE() << "no view along x";
  return {};
}

constexpr size_t kCentre = 2 * 5 + 2;

}  // namespace

TEST(Enhanced, EngineMatchesReferenceBitForBit) {
  const Volume v = make_phantom({43, 37, 31}, {0.8, 0.9, 1.2});
  const VolumeInfo info = volume_info(v);
  std::mt19937 rng(4411);
  std::uniform_real_distribution<double> unit(0, 1);
  const std::vector<std::string> targets = simd_targets();
  int climbs = 0, checked = 0, surfaces = 0;
  for (int B : {7, 16}) {
    const std::vector<ViewParams> views = sampled_views(v, 15, uint32_t(31 + B));
    for (size_t i = 0; i < views.size(); ++i) {
      RendererOptions o{EngineLevel::Parallel, B, 2};
      o.simd_target = targets[i % targets.size()];
      const Renderer fast(v, o);
      const View view = fast.view(views[i]);
      const ViewSetup& s = view.setup();
      DmipParams dp;
      dp.strength = i % 4 == 0 ? 1.0 : unit(rng);
      LmipParams lp;
      lp.threshold = info.min_physical() + (info.max_physical() - info.min_physical()) * (0.2 + 0.6 * unit(rng));
      MidaParams mp;
      mp.tf = i % 2 ? transfer_function_preset("ct-angio") : grey_transfer_function(-200, 600 + 600 * unit(rng));
      const double gammas[] = {-1, -0.5, 0, 0.4, 1};
      mp.gamma = gammas[i % 5];
      DepthImage dref, lref, mref;
      const Image dmip = render_dmip_reference(v, s, dp, &dref);
      const Image lmip = render_lmip_reference(v, s, lp, &lref);
      const ColorImage mida = render_mida_reference(v, s, mp, &mref);
      const Image mip = fast.render(view).image;
      for (size_t k = 0; k < mip.raw.size(); ++k) climbs += lmip.raw[k] != mip.raw[k];
      for (float x : mref.mm) surfaces += std::isfinite(x);
      for (int threads : {1, 2}) {
        RenderControl c;
        c.threads = threads;
        const std::string what = "block " + std::to_string(B) + " threads " + std::to_string(threads) + " simd " +
                                 o.simd_target + " " + describe(views[i]);
        DepthImage d, l, md;
        EXPECT_EQ(fast.render_dmip(view, dp, c, &d).image.raw, dmip.raw) << "dmip " << what;
        EXPECT_TRUE(same_bits(d.mm, dref.mm)) << "dmip depth " << what;
        EXPECT_EQ(fast.render_lmip(view, lp, c, &l).image.raw, lmip.raw) << "lmip " << what;
        EXPECT_TRUE(same_bits(l.mm, lref.mm)) << "lmip depth " << what;
        EXPECT_TRUE(same_bits(fast.render_mida(view, mp, c, &md).image.rgba, mida.rgba))
            << "mida gamma " << mp.gamma << " " << what;
        EXPECT_TRUE(same_bits(md.mm, mref.mm)) << "mida depth " << what;
        ++checked;
      }
    }
  }
  EXPECT_EQ(checked, 60);
  EXPECT_GT(climbs, 100);     // local maxima below the rays' maxima were found
  EXPECT_GT(surfaces, 1000);  // and MIDA rays reaching opacity 1/2
}

TEST(Enhanced, DmipOfStrengthZeroIsTheMipAndWeighsNearerStructuresMore) {
  const Volume v = make_phantom({40, 36, 30});
  const Renderer r(v, {EngineLevel::Parallel, 8, 2});
  const View view = r.view(test::random_views(v.dims, v.spacing, Mode::Mip, 1, 5)[0]);
  DmipParams p;
  p.strength = 0;
  EXPECT_EQ(r.render_dmip(view, p).image.raw, r.render(view).image.raw);
  // Two equal bright voxels 20 mm apart on one ray: the nearer one gives the pixel, weighted as documented.
  std::vector<uint16_t> line(41, 100);
  line[10] = line[30] = 1100;
  const Volume lv = line_volume(line, 100);
  const Renderer lr(lv, {EngineLevel::Parallel, 8, 1});
  p.strength = 0.5;
  for (bool forward : {true, false}) {
    const View lview = lr.view(along_x(lr, forward));
    DepthImage d;
    const Image img = lr.render_dmip(lview, p, {}, &d).image;
    const double near[3] = {forward ? 10.0 : 30.0, 2, 2};
    const double mm = viewer_distance(lview.setup(), near);
    const double w = depth_cue_weight(lview.setup(), mm, 0.5);
    EXPECT_LT(w, 1);
    EXPECT_EQ(img.raw[kCentre], uint16_t(100 + std::floor(1000 * w + 0.5)));
    EXPECT_NEAR(d.mm[kCentre], mm, 1e-4);
  }
}

TEST(Enhanced, LmipTakesTheFirstLocalMaximumAboveTheThreshold) {
  // Front to back along +x: 100, 500 (above 400), 600, 550 (down: the climb ended at 600), 900 (the maximum).
  std::vector<uint16_t> line = {100, 100, 100, 500, 600, 550, 100, 100, 100, 100, 100, 100, 100, 900, 100};
  const Volume v = line_volume(line, 100);
  for (int B : {4, 16}) {  // blocks of 4: the climb crosses blocks, and a block of 100s only is passed over
    const Renderer r(v, {EngineLevel::Parallel, B, 1});
    LmipParams p;
    p.threshold = 400;
    const View fwd = r.view(along_x(r, true)), back = r.view(along_x(r, false));
    DepthImage d;
    EXPECT_EQ(r.render_lmip(fwd, p, {}, &d).image.raw[kCentre], 600) << "block " << B;
    const double at3[3] = {4, 2, 2};
    EXPECT_NEAR(d.mm[kCentre], viewer_distance(fwd.setup(), at3), 1e-4);
    EXPECT_EQ(r.render_lmip(back, p, {}).image.raw[kCentre], 900) << "block " << B;  // from the other side
    p.threshold = 950;                                                               // nothing reaches it: the MIP
    EXPECT_EQ(r.render_lmip(fwd, p).image.raw, r.render(fwd).image.raw);
    p.threshold = 520;  // 600 starts the climb
    EXPECT_EQ(r.render_lmip(fwd, p).image.raw[kCentre], 600);
  }
  // A climb that a passed-over block interrupts: 500 on a block's last plane, then 100s in the next block, then 800.
  line = {100, 100, 100, 100, 500, 100, 100, 100, 100, 800, 100};
  const Volume g = line_volume(line, 100);
  const Renderer r(g, {EngineLevel::Parallel, 4, 1});
  LmipParams p;
  p.threshold = 400;
  EXPECT_EQ(r.render_lmip(r.view(along_x(r, true)), p).image.raw[kCentre], 500);
}

TEST(Enhanced, MidaSpansVolumeRenderingToMip) {
  const Volume v = make_phantom({40, 36, 30}, {0.8, 0.9, 1.2});
  const Renderer r(v, {EngineLevel::Parallel, 16, 2});
  const std::vector<ViewParams> views = sampled_views(v, 6, 77);
  int lit = 0;
  for (const ViewParams& vp : views) {
    const View view = r.view(vp);
    MidaParams p;
    p.tf = transfer_function_preset("ct-angio");
    // gamma -1: volume rendering without shading.
    p.gamma = -1;
    VrtParams vr;
    vr.tf = p.tf;
    vr.shading.on = false;
    EXPECT_TRUE(same_bits(r.render_mida(view, p).image.rgba, render_vrt_reference(v, view.setup(), vr).rgba))
        << describe(vp);
    // gamma 1: the transfer function at each ray's maximum, the MIP pixel.
    p.gamma = 1;
    const ColorImage m = r.render_mida(view, p).image;
    const Image mip = r.render(view).image;
    const VolumeInfo info = volume_info(v);
    for (size_t i = 0; i < mip.raw.size(); ++i) {
      const double value = info.map.physical(int32_t(mip.raw[i]) - info.bias());
      double a = p.tf.opacity.front().y;
      for (size_t j = 1; j < p.tf.opacity.size(); ++j)
        if (value >= p.tf.opacity[j - 1].value)
          a = value >= p.tf.opacity[j].value
                  ? p.tf.opacity[j].y
                  : p.tf.opacity[j - 1].y + (p.tf.opacity[j].y - p.tf.opacity[j - 1].y) *
                                                (value - p.tf.opacity[j - 1].value) /
                                                (p.tf.opacity[j].value - p.tf.opacity[j - 1].value);
      if (m.rgba[4 * i + 3] == 0 && a == 0) continue;  // a ray without samples, or at no opacity
      EXPECT_NEAR(m.rgba[4 * i + 3], a, 1e-5) << describe(vp) << " pixel " << i;
      ++lit;
    }
  }
  EXPECT_GT(lit, 100);
}

TEST(Enhanced, BadParametersAndViewsAreRefusedByName) {
  const Volume v = make_phantom({20, 20, 20});
  const Renderer r(v, {EngineLevel::Parallel, 8, 1});
  auto expect = [](const std::string& param, const auto& f) {
    try {
      f();
      ADD_FAILURE() << "accepted; expected an error naming " << param;
    } catch (const Error& e) {
      EXPECT_EQ(e.parameter(), param) << e.what();
    }
  };
  const View mip = r.view({});
  ViewParams ap;
  ap.mode = Mode::Aip;
  const View aip = r.view(ap);
  MidaParams mp;
  mp.tf = transfer_function_preset("ct-bone");
  expect("mode", [&] { r.render_dmip(aip, {}); });
  expect("mode", [&] { r.render_lmip(aip, {}); });
  expect("mode", [&] { r.render_mida(aip, mp); });
  expect("mode", [&] { render_dmip_reference(v, aip.setup(), {}); });
  DmipParams dp;
  dp.strength = 1.5;
  expect("depth cue", [&] { r.render_dmip(mip, dp); });
  dp.strength = NAN;
  expect("depth cue", [&] { r.render_dmip(mip, dp); });
  LmipParams lp;
  lp.threshold = INFINITY;
  expect("threshold", [&] { r.render_lmip(mip, lp); });
  mp.gamma = 2;
  expect("mida gamma", [&] { r.render_mida(mip, mp); });
  mp.gamma = 0;
  mp.tf.gradient_opacity = {{0, 0}, {100, 1}};
  expect("transfer function", [&] { r.render_mida(mip, mp); });
  expect("window", [] { grey_transfer_function(10, 10); });
  // A renderer of a part of a volume: each ray depends on the order of all its samples.
  PartOf whole;
  whole.place.whole_dims = v.dims;
  whole.min_raw = volume_info(v).min_raw;
  whole.max_raw = volume_info(v).max_raw;
  const Renderer pr(test::crop_planes(v, 2, 0, 8), whole, {EngineLevel::Parallel, 8, 1});
  expect("part", [&] { pr.render_dmip(pr.view({}), {}); });
}
