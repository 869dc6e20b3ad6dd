// Every engine level, block size, SIMD target and thread count against the reference renderer, bit for bit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <thread>

#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/reference.hpp"
#include "src/render/engine.hpp"
#include "src/render/segment.hpp"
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

// The elevation (degrees) from which the principal axis of views at azimuth `az` is z:
// |sin e| / s_z = |cos e| max(|sin t| / s_x, |cos t| / s_y).
double elevation_of_z_switch(const Volume& v, double az) {
  const double t = az * M_PI / 180;
  return std::atan(v.spacing[2] *
                   std::max(std::abs(std::sin(t)) / v.spacing[0], std::abs(std::cos(t)) / v.spacing[1])) *
         180 / M_PI;
}

// A view of 57x83 pixels for the tests of paths and their edges.
ViewParams edge_view(double az, double el, double zoom) {
  ViewParams p;
  p.azimuth = az;
  p.elevation = el;
  p.zoom = zoom;
  p.width = 57;
  p.height = 83;
  return p;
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

// Every voxel of every block, against the volume, for each source type and block edges whose blocks are and are not
// multiples of the copy's 8x8 tiles; and the same bricks filled part by part into a whole's storage.
TEST(Engine, BricksHoldEveryVoxel) {
  const std::array<int64_t, 3> dims{61, 37, 53};
  const size_t n = size_t(dims[0] * dims[1] * dims[2]);
  std::vector<uint16_t> u16(n);
  std::vector<int16_t> i16(n);
  std::vector<uint8_t> u8(n);
  uint32_t seed = 12345;
  for (size_t i = 0; i < n; ++i) {
    seed = seed * 1664525u + 1013904223u;
    u16[i] = uint16_t(seed >> 16);
    i16[i] = int16_t(seed >> 16);
    u8[i] = uint8_t(seed >> 24);
  }
  for (int B : {8, 15, 16, 48}) {
    for (ScalarType t : {ScalarType::U16, ScalarType::I16, ScalarType::U8}) {
      BrickSource src;
      src.data = t == ScalarType::U16   ? static_cast<const void*>(u16.data())
                 : t == ScalarType::I16 ? static_cast<const void*>(i16.data())
                                        : static_cast<const void*>(u8.data());
      src.type = t;
      src.raw = false;
      src.dims = dims;
      auto raw = [&](size_t i) -> uint16_t {
        return t == ScalarType::U16 ? u16[i] : t == ScalarType::I16 ? uint16_t(int32_t(i16[i]) + 32768) : u8[i];
      };
      const BrickedVolume b = BrickedVolume::build(src, B, 0);
      const int64_t E = B + 1;
      uint16_t lo = 65535, hi = 0;
      int bad = 0;
      for (int64_t bz = 0; bz < b.nblocks[2]; ++bz)
        for (int64_t by = 0; by < b.nblocks[1]; ++by)
          for (int64_t bx = 0; bx < b.nblocks[0]; ++bx) {
            const size_t k = b.block_index(bx, by, bz);
            uint16_t mn = 65535, mx = 0;
            for (int64_t x = 0; x < E && bx * B + x < dims[0]; ++x)
              for (int64_t y = 0; y < E && by * B + y < dims[1]; ++y)
                for (int64_t z = 0; z < E && bz * B + z < dims[2]; ++z) {
                  const uint16_t r = raw(size_t(((bz * B + z) * dims[1] + by * B + y) * dims[0] + bx * B + x));
                  bad += b.block(k)[(x * E + y) * E + z] != r;
                  mn = std::min(mn, r);
                  mx = std::max(mx, r);
                }
            EXPECT_EQ(b.block_min[k], mn) << B;
            EXPECT_EQ(b.block_max[k], mx) << B;
            lo = std::min(lo, mn);
            hi = std::max(hi, mx);
          }
      EXPECT_EQ(bad, 0) << "block " << B << " type " << int(t);
      EXPECT_EQ(b.min_raw, lo);
      EXPECT_EQ(b.max_raw, hi);

      // Part by part (layers of blocks along z) into one whole storage: the same blocks.
      BrickedVolume w = BrickedVolume::whole(dims, {1, 1, 1}, t, B, 0);
      for (int64_t layer = 0; layer < b.nblocks[2]; ++layer) {
        const int64_t z0 = layer * B, z1 = layer + 1 == b.nblocks[2] ? dims[2] - 1 : (layer + 1) * B;
        BrickSource part = src;
        const size_t plane = size_t(dims[0] * dims[1]) * (t == ScalarType::U8 ? 1 : 2);
        part.data = static_cast<const char*>(src.data) + size_t(z0) * plane;
        part.dims = {dims[0], dims[1], z1 - z0 + 1};
        part.place.whole_dims = dims;
        part.place.origin = {0, 0, z0};
        w.fill(part);
      }
      EXPECT_EQ(w.min_raw, b.min_raw);
      EXPECT_EQ(w.max_raw, b.max_raw);
      EXPECT_EQ(w.block_max, b.block_max);
      EXPECT_EQ(w.block_min, b.block_min);
      EXPECT_EQ(std::memcmp(w.data.data(), b.data.data(), b.data.size() * 2), 0);
    }
  }
  // Signed bricks without negative values become unsigned ones, as a volume does.
  std::vector<int16_t> pos(n);
  for (size_t i = 0; i < n; ++i) pos[i] = int16_t(u16[i] >> 2);
  BrickSource s;
  s.data = pos.data();
  s.type = ScalarType::I16;
  s.raw = false;
  s.dims = dims;
  BrickedVolume b = BrickedVolume::build(s, 16, 0);
  b.make_unsigned();
  std::vector<uint16_t> as_u16(pos.begin(), pos.end());
  s.data = as_u16.data();
  s.type = ScalarType::U16;
  const BrickedVolume u = BrickedVolume::build(s, 16, 0);
  EXPECT_EQ(b.bias, 0);
  EXPECT_EQ(b.min_raw, u.min_raw);
  EXPECT_EQ(b.max_raw, u.max_raw);
  EXPECT_EQ(b.block_max, u.block_max);
  EXPECT_EQ(std::memcmp(b.data.data(), u.data.data(), u.data.size() * 2), 0);
  EXPECT_THROW(b.make_unsigned(), Error);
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
    const double e_switch = elevation_of_z_switch(v, az);
    for (double el : {1e-9, -1e-9, 7.0, -33.0, e_switch - 1e-6, e_switch + 1e-6, -e_switch + 1e-7, 90.0 - 1e-9})
      for (double zoom : {0.07, 0.6, 1.0, 2.3, 9.0, 40.0}) {
        views.push_back(edge_view(az, el, zoom));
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

// The tilted column kernels with lane bounds (which rows have a sample on a plane tested on their positions) against
// their scalar oracle on every target: random jobs through one block of edge 48, planes along x or y, rows whose z
// grows or falls down the column, z cells of a whole block (top bound with low bits 1) or of a last block or crop
// (low bits 0), every reduction, and the samples counted.
TEST(Engine, TiltedKernelsWithLaneBoundsMatchTheirOracle) {
  constexpr int64_t B = 48, E = B + 1;
  constexpr int64_t kOne = int64_t(1) << kFracBits;
  std::mt19937 rng(4242);
  std::vector<uint16_t> block(size_t(E * E * E + 2 * E * E + 256));
  for (uint16_t& x : block) x = uint16_t(rng() % 4096);
  auto uniform = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  auto fixed = [](double x) { return int64_t(std::llround(x * 4294967296.0)); };
  const std::vector<std::string> targets = simd_targets();
  int jobs = 0, with_samples = 0;
  for (int n = 0; n < 300; ++n) {
    const bool x_planes = n % 2 == 0;
    const int32_t count = 1 + int32_t(rng() % B);
    const double du = uniform(-0.9, 0.9), dv_plane = uniform(-1.0, 1.0);
    const double dv_row = (n % 3 == 0 ? -1 : 1) * uniform(0.2, 2.2);
    // At most 100 voxels of z from the first row to the last, so that with the planes' 48 every row stays within the
    // kernel's reach of the block's z cells (TiltJob::lane_bounds).
    const int32_t rows = 1 + int32_t(rng() % uint32_t(std::min(70.0, 100.0 / std::abs(dv_row))));
    // u stays within the block's cells on every plane (with a margin for the rounding to fixed point); rows start
    // within 20 voxels of the block's z range.
    const double u_lo = std::max(0.0, -du * (count - 1)) + 1e-6,
                 u_hi = (B - 1) - std::max(0.0, du * (count - 1)) - 1e-6;
    const double pv = uniform(-20.0, B + 20.0) - (dv_row < 0 ? 0.0 : dv_row * rows / 2);
    const int64_t top = n % 4 == 1 ? int64_t(30 + rng() % 18) * kOne : B * kOne - 1;  // a crop's, or a block's
    const int64_t bottom = n % 5 == 2 ? int64_t(rng() % 10) * kOne : 0;
    int64_t p0 = fixed(pv), d_row = fixed(dv_row), d_plane = fixed(dv_plane);
    if (n % 3 == 1) {  // positions on the cells' borders (whole and quarter voxels), or a few units past them
      p0 = fixed(std::round(pv)) + (n % 2 ? int64_t(rng() % 256) : 0);
      d_row = (n % 2 ? -1 : 1) * int64_t(1 + rng() % 8) * (kOne / 4);
      d_plane = (int64_t(rng() % 5) - 2) * (kOne / 4);
    }
    const int64_t pu = fixed(uniform(u_lo, u_hi));
    const int32_t k0 = int32_t(rng() % (B - count + 1));
    auto describe = [&](auto& j, SimdTarget t) {  // the job for the target, but for its pixels and counter
      j.block = block.data();
      j.su = int32_t(x_planes ? E : E * E);
      j.sm = int32_t(x_planes ? E * E : E);
      j.pu = pu;
      j.du = fixed(du);
      j.k0 = k0;
      j.count = count;
      j.rows = rows;
      j.pv = p0;
      j.dv_row = d_row;
      j.dv_plane = d_plane;
      j.group = rows_per_tilt_group(t, d_row);
      j.lane_bounds = true;
      j.lo8 = uint32_t(bottom >> 8);
      j.hi8 = uint32_t(top >> 8);
      j.hi_low = uint32_t(top & 255);
    };
    for (const std::string& name : targets) {
      const SimdTarget t = simd_target_named(name);
      for (Op op : {Op::Max, Op::Min}) {
        std::vector<uint16_t> want(static_cast<size_t>(rows)), got(static_cast<size_t>(rows));
        for (int32_t r = 0; r < rows; ++r) want[size_t(r)] = got[size_t(r)] = uint16_t(rng() % 3000);
        int64_t counted_want = 0, counted_got = 0;
        TiltJob a{}, b{};
        describe(a, t);
        describe(b, t);
        a.pixels = want.data();
        a.counted = &counted_want;
        b.pixels = got.data();
        b.counted = &counted_got;
        op == Op::Max ? cast_tilt_scalar<MaxReducer>(a) : cast_tilt_scalar<MinReducer>(a);
        op == Op::Max ? simd_kernels<MaxReducer>(t).tilt(b) : simd_kernels<MinReducer>(t).tilt(b);
        ASSERT_EQ(got, want) << name << " job " << n;
        ASSERT_EQ(counted_got, counted_want) << name << " job " << n;
        with_samples += counted_want > 0;
      }
      std::vector<SumCount> want(static_cast<size_t>(rows)), got(static_cast<size_t>(rows));
      int64_t counted_want = 0, counted_got = 0;
      auto sum_job = [&](std::vector<SumCount>& px, int64_t& counted) {
        SumTiltJob j{};
        describe(j, t);
        j.pixels = px.data();
        j.counted = &counted;
        return j;
      };
      cast_tilt_scalar<MeanReducer>(sum_job(want, counted_want));
      simd_kernels<MeanReducer>(t).tilt(sum_job(got, counted_got));
      for (int32_t r = 0; r < rows; ++r) {
        ASSERT_EQ(got[size_t(r)].sum, want[size_t(r)].sum) << name << " job " << n << " row " << r;
        ASSERT_EQ(got[size_t(r)].count, want[size_t(r)].count) << name << " job " << n << " row " << r;
      }
      ASSERT_EQ(counted_got, counted_want) << name << " job " << n;
      ++jobs;
    }
  }
  EXPECT_EQ(jobs, 300 * int(targets.size()));
  EXPECT_GT(with_samples, jobs);  // most jobs take samples
}

// Blocks of 84 voxels and more: the tilted column path takes its row intervals from the engine (a row's z over a
// block's planes could then come within 256 voxels of another cell's), up to 83 it tests lanes; both give the
// reference image.
TEST(Engine, TiltedViewsWithLargeBlocksMatchReference) {
  const Volume v = make_phantom({90, 87, 95}, {0.8, 0.7, 1.1});
  for (int B : {83, 84, 100}) {
    Engine e(v, {EngineLevel::Parallel, B, 2});
    for (double el : {6.0, 31.0, -38.0})
      for (double zoom : {0.3, 1.0, 4.0}) {
        const ViewSetup view = make_view(v.dims, v.spacing, edge_view(23.0 + el, el, zoom));
        expect_same(e.render(view), render_reference(v, view),
                    "B=" + std::to_string(B) + " el " + std::to_string(el) + " zoom " + std::to_string(zoom));
      }
  }
}

TEST(Engine, SteepViewsMatchReferenceOnEveryTarget) {
  // Views whose principal axis is z (the steep path): elevations from just past the switch to z up to 90 degrees,
  // azimuths exactly on and near the axes, tiny and huge zooms, every mode, slabs and crop boxes, anisotropic
  // spacing, blocks of edge 7 (the smallest the path takes), 16 and the default, one and two threads.
  const Volume v = make_phantom({45, 38, 41}, {0.7, 0.9, 1.3});
  const Mode kModes[] = {Mode::Mip, Mode::MinIp, Mode::Aip};
  std::vector<ViewParams> views;
  int i = 0;
  for (double az : {0.0, 1e-9, 45.0, 90.0, 137.3, 180.0, 270.0 - 1e-9, -30.0}) {
    const double e_switch = elevation_of_z_switch(v, az);
    for (double el : {e_switch + 1e-6, e_switch + 2.5, 63.7, 80.0, 89.0, 90.0 - 1e-9, 90.0, -75.0})
      for (double zoom : {0.07, 1.0, 9.0, 40.0}) {
        ViewParams p = edge_view(az, el, zoom);
        p.mode = kModes[i % 3];
        if (i % 4 == 1) {
          p.slab = 6 + i % 7;
          p.slab_offset = (i % 5) - 2.0;
        }
        if (i % 5 == 2) {
          p.crop = true;
          p.crop_box.lo = {3, 1 + i % 9, 4};
          p.crop_box.hi = {40 - i % 11, 30, 37};
        }
        views.push_back(p);
        ++i;
      }
  }
  int renders = 0;
  for (const std::string& target : simd_targets()) {
    std::vector<std::unique_ptr<Engine>> engines;
    for (const EngineOptions& base :
         {EngineOptions{EngineLevel::Skipping, 16, 1}, EngineOptions{EngineLevel::Parallel, 7, 2},
          EngineOptions{EngineLevel::Parallel, kDefaultBlock, 2}}) {
      EngineOptions o = base;
      o.simd_target = target;
      engines.push_back(std::make_unique<Engine>(v, o));
    }
    for (const ViewParams& p : views) {
      const ViewSetup view = make_view(v.dims, v.spacing, p);
      ASSERT_EQ(view.m, 2) << test::describe(p);
      const Image ref = render_reference(v, view);
      for (const auto& e : engines) {
        expect_same(e->render(view), ref,
                    target + " B=" + std::to_string(e->options().block) + " " + test::describe(p));
        ++renders;
      }
    }
  }
  EXPECT_EQ(views.size(), 8u * 8u * 4u);
  EXPECT_GE(renders, 3 * 256);
}
