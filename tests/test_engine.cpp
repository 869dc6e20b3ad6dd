// Every engine level, block size, SIMD target and thread count against the reference renderer, bit for bit.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <thread>

#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/reference.hpp"
#include "src/render/engine.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::expect_same;

namespace {

struct Shape {
  std::array<int64_t, 3> dims;
  std::array<double, 3> spacing;
};

std::vector<ViewParams> random_views(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<ViewParams> views;
  for (int i = 0; i < n; ++i) views.push_back(test::random_camera(rng, i, 90));
  return views;
}

const EngineLevel kLevels[] = {EngineLevel::Blocked, EngineLevel::Superscalar, EngineLevel::Skipping,
                               EngineLevel::Parallel};

}  // namespace

TEST(Engine, EveryLevelMatchesReferenceOnRandomViews) {
  const Shape shapes[] = {
      {{37, 29, 23}, {0.9, 1.1, 1.6}},  // odd dims, anisotropic
      {{20, 33, 9}, {0.5, 0.5, 2.5}},   // thick slices
      {{5, 4, 3}, {1, 1, 1}},           // smaller than one block
  };
  int views = 0;
  for (const Shape& sh : shapes) {
    const Volume v = make_phantom(sh.dims, sh.spacing);
    for (int B : {4, 7, 16, 32}) {
      std::vector<std::unique_ptr<Engine>> engines;
      for (EngineLevel l : kLevels) engines.push_back(std::make_unique<Engine>(v, EngineOptions{l, B, 2}));
      for (const ViewParams& p : random_views(B == 16 ? 70 : 12, uint32_t(B * 1000 + sh.dims[0]))) {
        const ViewSetup view = make_view(v.dims, v.spacing, p);
        const Image ref = render_reference(v, view);
        for (const auto& e : engines) {
          std::ostringstream what;
          what << level_name(e->options().level) << " B=" << B << " dims " << sh.dims[0] << "x" << sh.dims[1] << "x"
               << sh.dims[2] << " az " << p.azimuth << " el " << p.elevation << " zoom " << p.zoom << " size "
               << p.width << "x" << p.height;
          expect_same(e->render(view), ref, what.str());
        }
        ++views;
      }
    }
  }
  EXPECT_GE(views, 200);
}

TEST(Engine, EverySimdTargetMatchesReference) {
  const Volume v = make_phantom({41, 35, 30}, {0.8, 0.8, 1.2});
  for (const std::string& target : simd_targets()) {
    EngineOptions o{EngineLevel::Superscalar, 16, 1};
    o.simd_target = target;
    Engine e(v, o);
    ASSERT_EQ(simd_target_name(e.target()), target);
    for (const ViewParams& p : random_views(25, 99)) {
      const ViewSetup view = make_view(v.dims, v.spacing, p);
      expect_same(e.render(view), render_reference(v, view), target);
    }
  }
  EngineOptions bad;
  bad.simd_target = "NO_SUCH_TARGET";
  EXPECT_THROW(Engine(v, bad), Error);
}

TEST(Engine, ThreadCountsAndConcurrentRendersGiveTheSameImage) {
  const Volume v = make_phantom({48, 40, 44});
  Engine one(v, {EngineLevel::Parallel, 12, 1}), many(v, {EngineLevel::Parallel, 12, 4});
  const auto views = random_views(16, 5);
  std::vector<Image> ref;
  for (const auto& p : views) ref.push_back(render_reference(v, make_view(v.dims, v.spacing, p)));
  for (size_t i = 0; i < views.size(); ++i) {
    const ViewSetup view = make_view(v.dims, v.spacing, views[i]);
    expect_same(one.render(view), ref[i], "1 thread");
    expect_same(many.render(view), ref[i], "4 threads");
    for (int t : {1, 2, 3, 7}) expect_same(many.render(view, t), ref[i], std::to_string(t) + " threads for one call");
  }
  EXPECT_THROW(many.render(make_view(v.dims, v.spacing, views[0]), -1), Error);
  EXPECT_THROW(many.render(make_view(v.dims, v.spacing, views[0]), 1025), Error);
  // Several threads rendering the same engine at once.
  std::vector<std::thread> pool;
  std::vector<int> ok(4, 1);
  for (int t = 0; t < 4; ++t)
    pool.emplace_back([&, t] {
      for (size_t i = t; i < views.size(); i += 2) {
        const Image img = many.render(make_view(v.dims, v.spacing, views[i]));
        if (img.raw != ref[i].raw) ok[t] = 0;
      }
    });
  for (auto& th : pool) th.join();
  for (int t = 0; t < 4; ++t) EXPECT_EQ(ok[t], 1) << t;
}

TEST(Engine, BricksHoldBlockMaxima) {
  const Volume v = make_phantom({30, 20, 10});
  const BrickedVolume b = BrickedVolume::build(v, 8);
  EXPECT_EQ(b.nblocks, (std::array<int64_t, 3>{4, 3, 2}));
  for (int64_t bz = 0; bz < 2; ++bz)
    for (int64_t by = 0; by < 3; ++by)
      for (int64_t bx = 0; bx < 4; ++bx) {
        uint16_t mx = 0;
        for (int64_t k = bz * 8; k <= std::min<int64_t>(bz * 8 + 8, 9); ++k)
          for (int64_t j = by * 8; j <= std::min<int64_t>(by * 8 + 8, 19); ++j)
            for (int64_t i = bx * 8; i <= std::min<int64_t>(bx * 8 + 8, 29); ++i) mx = std::max(mx, v.at(i, j, k));
        EXPECT_EQ(b.block_max[b.block_index(bx, by, bz)], mx);
      }
  EXPECT_THROW(BrickedVolume::build(v, 2), Error);
  EXPECT_THROW(BrickedVolume::build(v, 300), Error);
}

TEST(Engine, RealDatasetMatchesReference) {
  const std::string root = test::datasets_dir();
  if (root.empty()) GTEST_SKIP() << "no ../shared/datasets";
  const Loaded l = load_volume({root + "/topcow-cow-crops/example_input_dummy_mra.mha"}, {});
  const Loaded ct = load_volume({root + "/lidc-idri-0001-ct-contrast/dicom"}, {});
  for (const Volume* v : {&l.volume, &ct.volume}) {
    Engine e(*v, {EngineLevel::Parallel, kDefaultBlock, 2});
    Engine s(*v, {EngineLevel::Superscalar, 24, 1});
    int n = 0;
    for (ViewParams p : random_views(v == &ct.volume ? 6 : 30, 3)) {
      if (v == &ct.volume) p.width = p.height = 96;
      const ViewSetup view = make_view(v->dims, v->spacing, p);
      const Image ref = render_reference(*v, view);
      expect_same(e.render(view), ref, "parallel view " + std::to_string(n));
      expect_same(s.render(view), ref, "superscalar view " + std::to_string(n++));
    }
  }
}

TEST(Engine, TiltedColumnsAndAxisSwitchesMatchReference) {
  // Views that exercise the tilted column path and its edges: elevations near the switch of the principal axis
  // to z, azimuths near the x/y switch, views within 1e-9 degrees of axis-aligned, tiny and huge zooms (rows whose
  // z span fits the kernel's window by a wide margin, just fits, or does not fit), anisotropic spacing.
  const Volume v = make_phantom({45, 38, 41}, {0.7, 0.9, 1.3});
  std::vector<ViewParams> views;
  for (double az : {0.0, 1e-9, 30.0, 45.0 - 1e-9, 45.0, 45.0 + 1e-9, 137.0, 270.0 - 1e-9}) {
    const double t = az * M_PI / 180;
    // Principal axis z from this elevation on: |sin e| / s_z = |cos e| max(|sin t| / s_x, |cos t| / s_y).
    const double e_switch =
        std::atan(v.spacing[2] * std::max(std::abs(std::sin(t)) / v.spacing[0], std::abs(std::cos(t)) / v.spacing[1])) *
        180 / M_PI;
    for (double el : {1e-9, -1e-9, 7.0, -33.0, e_switch - 1e-6, e_switch + 1e-6, -e_switch + 1e-7, 90.0 - 1e-9})
      for (double zoom : {0.07, 0.6, 1.0, 2.3, 9.0, 40.0}) {
        ViewParams p;
        p.azimuth = az;
        p.elevation = el;
        p.zoom = zoom;
        p.width = 57;
        p.height = 83;
        views.push_back(p);
      }
  }
  Engine one(v, {EngineLevel::Skipping, 16, 1}), two(v, {EngineLevel::Parallel, 7, 2});
  for (const ViewParams& p : views) {
    const ViewSetup view = make_view(v.dims, v.spacing, p);
    const Image ref = render_reference(v, view);
    std::ostringstream what;
    what << "az " << p.azimuth << " el " << p.elevation << " zoom " << p.zoom;
    expect_same(one.render(view), ref, "skipping " + what.str());
    expect_same(two.render(view), ref, "parallel " + what.str());
  }
  EXPECT_EQ(views.size(), 8u * 8u * 6u);
}
