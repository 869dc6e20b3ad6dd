// Trilinear sampling: the sample definition against exact arithmetic, the reference against a double-precision
// renderer, and every schedule, block size, SIMD target and thread count against the reference bit for bit.
#include <gtest/gtest.h>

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
      ASSERT_EQ(cast_tri_simd(t, s, Op::Max), cast_tri_scalar<MaxReducer>(s)) << name << " " << i;
      ASSERT_EQ(cast_tri_simd(t, s, Op::Min), cast_tri_scalar<MinReducer>(s)) << name << " " << i;
      ASSERT_EQ(cast_tri_simd_sum(t, s), cast_tri_scalar<MeanReducer>(s).sum) << name << " " << i;
    }
  }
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
