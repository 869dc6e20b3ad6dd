// Every engine path forced over the views it accepts, on every SIMD target and with the scalar kernels, against the
// reference renderer bit for bit; the paths auto picks for each family of views; forced paths that cannot serve a view.
#include <gtest/gtest.h>

#include <map>
#include <random>

#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/renderer.hpp"
#include "src/render/engine.hpp"
#include "src/render/paths.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::expect_same;

namespace {

// Random views of every family: cell and trilinear sampling, parallel and perspective, rotations about z at elevation
// 0, views along the axes, slabs and crop boxes, every mode.
std::vector<ViewParams> family_views(const Volume& v, int n, uint32_t seed) {
  const Mode kModes[] = {Mode::Mip, Mode::MinIp, Mode::Aip};
  std::vector<ViewParams> views = test::random_views(v.dims, v.spacing, Mode::Mip, n, seed);
  std::mt19937 rng(seed + 1);
  std::uniform_int_distribution<int> pick(0, 2), over(1, 3);
  for (size_t i = 0; i < views.size(); ++i) {
    ViewParams& p = views[i];
    p.mode = kModes[pick(rng)];
    if (i % 3 == 1) {
      p.sampling = Sampling::Trilinear;
      p.oversample = over(rng);
    }
  }
  return views;
}

Schedule schedule_with(Path path, int block, bool simd, int threads) {
  Schedule s = schedule_of(EngineLevel::Parallel, block, threads);
  s.simd = simd;
  s.path = path;
  return s;
}

}  // namespace

TEST(Paths, EveryPathMatchesReferenceOnTheViewsItAcceptsOnEveryTarget) {
  const Volume v = make_phantom({39, 33, 29}, {0.8, 1.1, 1.4});
  const std::vector<ViewParams> views = family_views(v, 90, 27);
  std::vector<ViewSetup> setups;
  std::vector<Image> refs;
  for (const ViewParams& p : views) {
    setups.push_back(make_view(v.dims, v.spacing, p));
    refs.push_back(render_reference(v, setups.back()));
  }
  std::map<Path, int> accepted;
  std::vector<std::string> targets = simd_targets();
  targets.push_back("scalar");  // the scalar kernels (Schedule::simd false) on the best target
  for (const std::string& target : targets) {
    for (Path path : all_paths())
      for (int block : {7, 16}) {
        EngineOptions o;
        o.schedule = schedule_with(path, block, target != "scalar", block == 7 ? 2 : 1);
        if (target != "scalar") o.simd_target = target;
        const Engine e(v, o);
        for (size_t i = 0; i < views.size(); ++i) {
          const std::string why = path_refusal(path, setups[i], e.schedule(), block);
          const std::string what =
              target + " " + path_name(path) + " B=" + std::to_string(block) + " " + test::describe(views[i]);
          if (!why.empty()) {
            EXPECT_THROW(e.render(setups[i]), Error) << what;
            continue;
          }
          ASSERT_EQ(e.path_for(setups[i]), path) << what;
          expect_same(e.render(setups[i]), refs[i], what);
          ++accepted[path];
        }
      }
  }
  // Each path met enough of the views it serves (per target and block edge, a few at least).
  for (Path path : all_paths()) EXPECT_GE(accepted[path], int(targets.size()) * 2 * 4) << path_name(path);
}

TEST(Paths, AutoPicksTheDocumentedPathForEachFamilyOfViews) {
  const Volume v = make_phantom({40, 36, 30}, {0.9, 0.9, 1.2});
  auto view = [&](double az, double el, Sampling s = Sampling::Cell, double perspective = 0) {
    ViewParams p;
    p.azimuth = az;
    p.elevation = el;
    p.width = p.height = 48;
    p.sampling = s;
    p.perspective = perspective;
    return make_view(v.dims, v.spacing, p);
  };
  const ViewSetup about_z = view(30, 0), tilted = view(20, 25), steep = view(20, 80), along_z = view(0, 90),
                  perspective = view(20, 25, Sampling::Cell, 40), tri_about_z = view(30, 0, Sampling::Trilinear),
                  tri_steep = view(20, 80, Sampling::Trilinear), tri_perspective = view(30, 0, Sampling::Trilinear, 40);
  ASSERT_NE(about_z.m, 2);
  ASSERT_NE(tilted.m, 2);
  ASSERT_EQ(steep.m, 2);
  for (const std::string& target : simd_targets()) {
    EngineOptions o{EngineLevel::Parallel, kDefaultBlock, 1};
    o.simd_target = target;
    const Engine e(v, o);
    const SimdTarget t = e.target();
    const bool group = rows_per_tilt_group(t, tilted.Er[1]) >= std::max(2, column_lanes(t) / 4);
    const bool tri_group = rows_per_tilt_group(t, tri_about_z.tri[2].er) >= std::max(2, column_lanes(t) / 4);
    EXPECT_EQ(e.path_for(about_z), Path::Column) << target;
    EXPECT_EQ(e.path_for(tilted), group ? Path::Tilted : Path::Planar) << target;
    EXPECT_EQ(e.path_for(steep), steep_simd_supported(t) ? Path::Steep : Path::Planar) << target;
    EXPECT_EQ(e.path_for(along_z), Path::Planar) << target;
    EXPECT_EQ(e.path_for(perspective), Path::Rays) << target;
    EXPECT_EQ(e.path_for(tri_about_z), tri_group ? Path::TriColumn : Path::Trilinear) << target;
    EXPECT_EQ(e.path_for(tri_steep), Path::Trilinear) << target;
    EXPECT_EQ(e.path_for(tri_perspective), Path::Trilinear) << target;
  }
  // The fast targets take the column kernels for tilted and trilinear columns.
  const Engine best(v, EngineOptions{EngineLevel::Parallel, kDefaultBlock, 1});
  if (simd_target_name(best.target()).rfind("AVX", 0) == 0) {
    EXPECT_EQ(best.path_for(tilted), Path::Tilted);
    EXPECT_EQ(best.path_for(steep), Path::Steep);
    EXPECT_EQ(best.path_for(tri_about_z), Path::TriColumn);
  }
  // Without SIMD kernels, and with blocks too small for the steep kernels, the per-ray paths.
  const Engine scalar(v, EngineOptions{EngineLevel::Blocked, 16, 1});
  for (const ViewSetup* s : {&about_z, &tilted, &steep, &along_z}) EXPECT_EQ(scalar.path_for(*s), Path::Planar);
  EXPECT_EQ(scalar.path_for(tri_about_z), Path::Trilinear);
  const Engine small(v, EngineOptions{EngineLevel::Parallel, 6, 1});
  EXPECT_EQ(small.path_for(steep), Path::Planar);
  // The reference level has no paths.
  const Engine reference(v, EngineOptions{EngineLevel::Simple});
  EXPECT_EQ(reference.path_for(steep), Path::Auto);
}

TEST(Paths, AForcedPathThatCannotServeAViewIsAnErrorNamingThePath) {
  const Volume v = make_phantom({30, 28, 24});
  RendererOptions o;
  o.path = Path::Steep;
  const Renderer r(v, o);
  ViewParams p;
  p.width = p.height = 32;
  const View about_z = r.view(p);
  try {
    r.render(about_z);
    FAIL() << "steep rendered a view whose principal axis is not z";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "path");
    EXPECT_NE(std::string(e.what()).find("steep cannot serve this view"), std::string::npos) << e.what();
  }
  EXPECT_THROW(r.path(about_z), Error);
  p.elevation = 80;
  const View steep = r.view(p);
  EXPECT_EQ(r.path(steep), Path::Steep);
  const RenderResult res = r.render(steep);
  EXPECT_EQ(res.stats.path, Path::Steep);
  expect_same(res.image, render_reference(v, steep.setup()), "forced steep");

  RendererOptions on_reference(EngineLevel::Simple);
  on_reference.path = Path::Planar;
  EXPECT_THROW(Renderer(v, on_reference), Error);
  EXPECT_EQ(parse_path("tri-column"), Path::TriColumn);
  EXPECT_EQ(parse_path("auto"), Path::Auto);
  try {
    parse_path("diagonal");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "path");
    EXPECT_NE(std::string(e.what()).find("tri-column"), std::string::npos) << e.what();
  }
}

TEST(Paths, StatsNameThePathOfTheSchedule) {
  const Volume v = make_phantom({30, 28, 24});
  const Renderer r(v);
  for (const ViewParams& p : test::random_views(v.dims, v.spacing, Mode::Mip, 20, 5)) {
    const View view = r.view(p);
    EXPECT_EQ(r.render(view).stats.path, r.path(view)) << test::describe(p);
    EXPECT_EQ(r.render_partial(view).stats.path, r.path(view)) << test::describe(p);
  }
}
