// Trilinear sampling: the sample definition against exact arithmetic, the reference against a double-precision
// renderer, and every schedule, block size, SIMD target and thread count against the reference bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/engine.hpp"
#include "src/render/reducer.hpp"
#include "src/render/segment.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::describe;
using mipcast::test::expect_same;

namespace {

const Mode kModes[] = {Mode::Mip, Mode::MinIp, Mode::Aip};

std::vector<ViewParams> trilinear_views(const Volume& v, Mode mode, int n, uint32_t seed) {
  std::vector<ViewParams> views = test::random_views(v.dims, v.spacing, mode, n, seed);
  for (size_t i = 0; i < views.size(); ++i) {
    views[i].sampling = Sampling::Trilinear;
    views[i].oversample = 1 + int(i % 3);
  }
  return views;
}

}  // namespace

TEST(Trilinear, SampleWithinOneUnitOfExact) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> value(0, 65535);
  std::uniform_int_distribution<int64_t> frac(0, (int64_t(1) << kFracBits) - 1);
  for (int i = 0; i < 200000; ++i) {
    uint16_t v[2][2][2];
    double w[3];
    float wf[3];
    for (int a = 0; a < 3; ++a) {
      const int64_t p = frac(rng);
      wf[a] = weight_of(p);
      w[a] = double(wf[a]);
    }
    double exact = 0;
    for (int x = 0; x < 2; ++x)
      for (int y = 0; y < 2; ++y)
        for (int z = 0; z < 2; ++z) {
          v[x][y][z] = uint16_t(value(rng));
          exact += (x ? w[0] : 1 - w[0]) * (y ? w[1] : 1 - w[1]) * (z ? w[2] : 1 - w[2]) * v[x][y][z];
        }
    ASSERT_LT(std::abs(double(trilinear(v, wf[0], wf[1], wf[2])) - exact), 1.0) << i;
  }
  // Weight 0 takes the lower voxel whatever the upper one holds.
  const uint16_t edge[2][2][2] = {{{7, 65535}, {65535, 65535}}, {{65535, 65535}, {65535, 65535}}};
  EXPECT_EQ(trilinear(edge, 0, 0, 0), 7);
}

TEST(Trilinear, ReferenceWithinOneUnitOfDoublePrecision) {
  const Volume v = make_phantom({23, 19, 15}, {0.9, 1.1, 1.6});
  int pixels = 0;
  for (Mode mode : kModes)
    for (const ViewParams& p : trilinear_views(v, mode, 12, 41 + uint32_t(mode))) {
      const ViewSetup view = make_view(v.dims, v.spacing, p);
      const Image ref = render_reference(v, view);
      const std::vector<double> exact = render_accurate(v, view);
      size_t worse = 0;
      for (size_t i = 0; i < exact.size(); ++i) worse += std::abs(double(ref.raw[i]) - exact[i]) >= 1.0;
      // A sample within 1e-6 voxel of a box face may count in one and not in the other.
      EXPECT_LE(worse, exact.size() / 200) << describe(p);
      pixels += int(exact.size());
    }
  EXPECT_GT(pixels, 10000);
}

TEST(Trilinear, OversamplingAddsSamplesAndStaysInsideTheVolumeRange) {
  const Volume v = make_phantom({30, 30, 30});
  Engine e(v, {EngineLevel::Superscalar, 8, 1});  // no skipping: every sample counts
  uint64_t samples[3] = {};
  for (int n : {1, 2, 4}) {
    ViewParams p;
    p.azimuth = 30;
    p.elevation = 20;
    p.sampling = Sampling::Trilinear;
    p.oversample = n;
    RenderCounters counters;
    const ViewSetup view = make_view(v.dims, v.spacing, p);
    std::vector<uint16_t> out(size_t(view.width) * size_t(view.height));
    e.render_into(view, 0, out.data(), &counters, nullptr);
    samples[n / 2] = counters.samples;
    for (uint16_t x : out) ASSERT_TRUE(x >= v.min_raw && x <= v.max_raw);
  }
  EXPECT_NEAR(double(samples[1]) / double(samples[0]), 2.0, 0.05);
  EXPECT_NEAR(double(samples[2]) / double(samples[0]), 4.0, 0.1);
}

TEST(Trilinear, EveryScheduleMatchesReferenceOnRandomViews) {
  struct Shape {
    std::array<int64_t, 3> dims;
    std::array<double, 3> spacing;
  };
  const Shape shapes[] = {{{37, 29, 23}, {0.9, 1.1, 1.6}}, {{20, 33, 9}, {0.5, 0.5, 2.5}}, {{5, 4, 3}, {1, 1, 1}}};
  for (Mode mode : kModes) {
    int views = 0;
    for (const Shape& sh : shapes) {
      const Volume v = make_phantom(sh.dims, sh.spacing);
      for (int B : {4, 7, 16}) {
        std::vector<std::unique_ptr<Engine>> engines;
        for (EngineLevel l :
             {EngineLevel::Blocked, EngineLevel::Superscalar, EngineLevel::Skipping, EngineLevel::Parallel})
          engines.push_back(std::make_unique<Engine>(v, EngineOptions{l, B, 3}));
        for (const ViewParams& p :
             trilinear_views(v, mode, B == 7 ? 50 : 12, uint32_t(B * 104729 + sh.dims[0] + int(mode) * 17))) {
          const ViewSetup view = make_view(v.dims, v.spacing, p);
          const Image ref = render_reference(v, view);
          for (size_t e = 0; e < engines.size(); ++e) {
            expect_same(engines[e]->render(view), ref,
                        "engine " + std::to_string(e) + " B=" + std::to_string(B) + " " + describe(p));
            if (e + 1 == engines.size()) expect_same(engines[e]->render(view, 1), ref, "1 thread " + describe(p));
          }
          ++views;
        }
      }
    }
    EXPECT_GE(views, 200) << mode_name(mode);
  }
}

TEST(Trilinear, EverySimdTargetMatchesReference) {
  const Volume v = make_phantom({41, 35, 30}, {0.8, 0.8, 1.2});
  for (const std::string& target : simd_targets()) {
    for (Mode mode : kModes) {
      EngineOptions o{EngineLevel::Skipping, 16, 1};
      o.simd_target = target;
      Engine e(v, o);
      for (const ViewParams& p : trilinear_views(v, mode, 15, 321)) {
        const ViewSetup view = make_view(v.dims, v.spacing, p);
        expect_same(e.render(view), render_reference(v, view), target + " " + describe(p));
      }
    }
  }
}

// Each target's kernel against the scalar loop on random segments of a random block, every reduction.
TEST(Trilinear, KernelMatchesScalarOracleOnEveryTarget) {
  const int B = 20, E = B + 1;
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> value(0, 65535);
  std::vector<uint16_t> block(size_t(E * E * E + 2 * E * E + 256));
  for (auto& x : block) x = uint16_t(value(rng));
  std::uniform_int_distribution<int64_t> pos(0, (int64_t(B) << kFracBits) - 1);
  std::uniform_int_distribution<int> count(1, 90);
  for (const std::string& name : simd_targets()) {
    const SimdTarget t = simd_target_named(name);
    for (int i = 0; i < 3000; ++i) {
      // A segment from a random point to another, both inside the block's cells.
      TriSegment s;
      s.block = block.data();
      s.sx = E * E;
      s.sy = E;
      s.count = count(rng);
      for (int a = 0; a < 3; ++a) {
        const int64_t from = pos(rng), to = i % 5 == 0 ? from : pos(rng);
        s.d[a] = s.count > 1 ? (to - from) / (s.count - 1) : 0;
        s.p0[a] = from;
      }
      ASSERT_EQ(simd_kernels<MaxReducer>(t).tri(s), cast_tri_scalar<MaxReducer>(s)) << name << " " << i;
      ASSERT_EQ(simd_kernels<MinReducer>(t).tri(s), cast_tri_scalar<MinReducer>(s)) << name << " " << i;
      const SumCount sum = simd_kernels<MeanReducer>(t).tri(s), want = cast_tri_scalar<MeanReducer>(s);
      ASSERT_EQ(sum.sum, want.sum) << name << " " << i;
      ASSERT_EQ(sum.count, want.count) << name << " " << i;
    }
  }
}

// The column kernel (vertical sample planes) against its scalar loop on random jobs: rows whose z span fits the
// window or not, steps up and down, rows with and without samples on each plane, every reduction.
TEST(Trilinear, ColumnKernelMatchesScalarOracleOnEveryTarget) {
  const int B = 40, E = B + 1;
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> value(0, 65535);
  std::vector<uint16_t> block(size_t(E * E * E + 2 * E * E + 256));
  for (auto& x : block) x = uint16_t(value(rng));
  std::uniform_real_distribution<double> unit(0, 1);
  const int64_t one = int64_t(1) << kFracBits;
  for (const std::string& name : simd_targets()) {
    const SimdTarget t = simd_target_named(name);
    for (int i = 0; i < 1500; ++i) {
      TriColumnJob j;
      j.block = block.data();
      j.sx = E * E;
      j.sy = E;
      j.count = 1 + int32_t(unit(rng) * 60);
      j.rows = 1 + int32_t(unit(rng) * 40);
      const int64_t span = int64_t(unit(rng) * 3 * double(one));  // z step per row: up to 3 voxels
      j.dv_row = i % 2 ? span : -span;
      j.group = rows_per_tilt_group(t, j.dv_row);
      if (i % 7 == 0) j.group = std::min(j.rows, column_lanes(t));  // may not fit the window: the plain loop
      // Every position stays within the block's cells: x, y from a start toward an end, z within [0, B).
      auto path = [&](int64_t& p0, int64_t& d) {
        const int64_t a = int64_t(unit(rng) * double(B - 1) * double(one)),
                      b = int64_t(unit(rng) * double(B - 1) * double(one));
        p0 = a;
        d = j.count > 1 ? (b - a) / (j.count - 1) : 0;
      };
      path(j.px, j.dx);
      path(j.py, j.dy);
      const int64_t zspan = std::abs(j.dv_row) * (j.rows - 1);
      const int64_t room = (int64_t(B - 1) << kFracBits) - zspan;
      if (room <= 0) continue;
      const int64_t z0 = int64_t(unit(rng) * double(room)), z1 = int64_t(unit(rng) * double(room));
      j.dv_plane = j.count > 1 ? (z1 - z0) / (j.count - 1) : 0;
      j.pv = z0 + (j.dv_row < 0 ? zspan : 0);
      std::vector<int32_t> ra(size_t(j.count)), rb(size_t(j.count));
      for (int32_t k = 0; k < j.count; ++k) {
        const int32_t a = int32_t(unit(rng) * j.rows), b = int32_t(unit(rng) * j.rows);
        ra[size_t(k)] = unit(rng) < 0.6 ? 0 : std::min(a, b);
        rb[size_t(k)] = unit(rng) < 0.6 ? j.rows - 1 : unit(rng) < 0.1 ? -1 : std::max(a, b);
      }
      j.ra = ra.data();
      j.rb = rb.data();
      std::vector<uint16_t> simd_max(size_t(j.rows), 0), ref_max(size_t(j.rows), 0);
      std::vector<uint16_t> simd_min(size_t(j.rows), 65535), ref_min(size_t(j.rows), 65535);
      std::vector<SumCount> simd_sum(size_t(j.rows)), ref_sum(size_t(j.rows));
      j.pixels = simd_max.data();
      simd_kernels<MaxReducer>(t).tri_column(j);
      j.pixels = ref_max.data();
      cast_tri_column_scalar<MaxReducer>(j);
      j.pixels = simd_min.data();
      simd_kernels<MinReducer>(t).tri_column(j);
      j.pixels = ref_min.data();
      cast_tri_column_scalar<MinReducer>(j);
      ASSERT_EQ(simd_max, ref_max) << name << " " << i;
      ASSERT_EQ(simd_min, ref_min) << name << " " << i;
      // The sum kernel: the same job on SumCount accumulators.
      SumTriColumnJob s;
      s.block = j.block, s.sx = j.sx, s.sy = j.sy, s.px = j.px, s.py = j.py, s.dx = j.dx, s.dy = j.dy;
      s.pv = j.pv, s.dv_row = j.dv_row, s.dv_plane = j.dv_plane, s.count = j.count, s.rows = j.rows;
      s.group = j.group, s.ra = j.ra, s.rb = j.rb;
      s.pixels = simd_sum.data();
      simd_kernels<MeanReducer>(t).tri_column(s);
      s.pixels = ref_sum.data();
      cast_tri_column_scalar<MeanReducer>(s);
      for (int32_t r = 0; r < j.rows; ++r) {
        ASSERT_EQ(simd_sum[size_t(r)].sum, ref_sum[size_t(r)].sum) << name << " " << i << " row " << r;
        ASSERT_EQ(simd_sum[size_t(r)].count, ref_sum[size_t(r)].count) << name << " " << i << " row " << r;
      }
    }
  }
}

// Views at the edges of the trilinear paths: elevations at and near 45 degrees (the switch between vertical and
// perpendicular sample planes), rotations about z, views within 1e-9 degrees of axis-aligned, tiny and huge zooms,
// anisotropic spacing, and rows too far apart in z for one window.
TEST(Trilinear, PathEdgesMatchReference) {
  const Volume v = make_phantom({33, 27, 21}, {0.6, 0.9, 1.7});
  Engine fast(v, {EngineLevel::Parallel, 8, 2}), other(v, {EngineLevel::Skipping, 13, 1});
  int n = 0;
  for (double el : {0.0, 1e-9, -1e-9, 30.0, 44.999999, 45.0, 45.000001, -45.0, 60.0, 89.999999999, 90.0})
    for (double az : {0.0, 1e-9, 37.0, 90.0, 180.0 - 1e-9, 271.0})
      for (double zoom : {0.07, 1.0, 6.0, 40.0}) {
        ViewParams p;
        p.azimuth = az;
        p.elevation = el;
        p.zoom = zoom;
        p.width = 23;
        p.height = 31;
        p.sampling = Sampling::Trilinear;
        p.oversample = 1 + n % 3;
        p.mode = kModes[n % 3];
        const ViewSetup view = make_view(v.dims, v.spacing, p);
        const Image ref = render_reference(v, view);
        expect_same(fast.render(view), ref, "parallel " + describe(p));
        expect_same(other.render(view), ref, "skipping " + describe(p));
        ++n;
      }
  EXPECT_GE(n, 200);
}

TEST(Trilinear, ThreadCountsGiveTheSameImage) {
  const Volume v = make_phantom({48, 40, 44});
  Engine many(v, {EngineLevel::Parallel, 12, 4});
  for (const ViewParams& p : trilinear_views(v, Mode::Mip, 8, 77)) {
    const ViewSetup view = make_view(v.dims, v.spacing, p);
    const Image ref = render_reference(v, view);
    for (int t : {1, 2, 3, 7}) expect_same(many.render(view, t), ref, std::to_string(t) + " threads " + describe(p));
  }
}

TEST(Trilinear, ParametersAreChecked) {
  EXPECT_EQ(parse_sampling("cell"), Sampling::Cell);
  EXPECT_EQ(parse_sampling("trilinear"), Sampling::Trilinear);
  auto parameter = [](auto f) {
    try {
      f();
    } catch (const Error& e) {
      return e.parameter();
    }
    return std::string("(no error)");
  };
  EXPECT_EQ(parameter([] { parse_sampling("cubic"); }), "sampling");
  const std::array<int64_t, 3> dims{10, 10, 10};
  const std::array<double, 3> sp{1, 1, 1};
  ViewParams p;
  p.sampling = Sampling::Trilinear;
  for (int bad : {0, -1, kMaxOversample + 1}) {
    p.oversample = bad;
    EXPECT_EQ(parameter([&] { make_view(dims, sp, p); }), "oversample") << bad;
  }
  p.sampling = Sampling::Cell;
  p.oversample = 2;
  EXPECT_EQ(parameter([&] { make_view(dims, sp, p); }), "oversample");
  p.oversample = 1;
  const Volume v = make_phantom(dims);
  EXPECT_EQ(parameter([&] { render_accurate(v, make_view(dims, sp, p)); }), "sampling");
}

TEST(Trilinear, AccurateRendersRowsOnThreadsWithProgress) {
  const Volume v = make_phantom({30, 26, 22}, {0.8, 0.9, 1.3});
  ViewParams p;
  p.azimuth = 37;
  p.elevation = -20;
  p.width = 41;
  p.height = 35;
  p.sampling = Sampling::Trilinear;
  p.oversample = 3;
  const ViewSetup view = make_view(v.dims, v.spacing, p);
  AccurateOptions one;
  one.threads = 1;
  const std::vector<double> a = render_accurate(v, view, one);
  std::vector<double> seen;
  AccurateOptions two;
  two.threads = 2;
  two.progress = [&](double f) { seen.push_back(f); };
  const std::vector<double> b = render_accurate(v, view, two);
  EXPECT_EQ(a, b);
  ASSERT_FALSE(seen.empty());
  EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end()));
  EXPECT_EQ(seen.back(), 1.0);
  AccurateOptions bad;
  bad.threads = -1;
  try {
    render_accurate(v, view, bad);
    ADD_FAILURE() << "threads -1 accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "threads");
  }
}
