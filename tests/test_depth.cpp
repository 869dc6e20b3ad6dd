// The depth of a projection: the engine's depth pass gives the reference's bits over random views (cell and
// trilinear, parallel and perspective, slabs and crops), MIP and MinIP, block sizes and thread counts; the depth is
// that of the nearest of equal maxima; other modes and images of another size are refused by name.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "mipcast/depth.hpp"
#include "mipcast/error.hpp"
#include "mipcast/renderer.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::describe;

namespace {
bool same_bits(const DepthImage& a, const DepthImage& b) {
  return a.width == b.width && a.height == b.height && a.mm.size() == b.mm.size() &&
         std::memcmp(a.mm.data(), b.mm.data(), a.mm.size() * sizeof(float)) == 0;
}
}  // namespace

TEST(Depth, EngineMatchesReferenceBitForBit) {
  const Volume v = make_phantom({43, 37, 31}, {0.8, 0.9, 1.2});
  int with_depth = 0, without = 0;
  for (int B : {7, 16})
    for (Mode mode : {Mode::Mip, Mode::MinIp}) {
      const Renderer fast(v, {EngineLevel::Parallel, B, 2});
      auto views = test::random_views(v.dims, v.spacing, mode, 20, uint32_t(7 * B + int(mode)));
      for (size_t i = 0; i < views.size(); ++i) {
        ViewParams p = views[i];
        if (i % 3 == 1) {
          p.sampling = Sampling::Trilinear;
          p.oversample = 1 + int(i % 2);
        }
        const View view = fast.view(p);
        const DepthImage ref = render_depth_reference(v, view.setup());
        for (int threads : {1, 2}) {
          RenderControl c;
          c.threads = threads;
          const DepthImage got = fast.depth(view, fast.render(view, c).image, c);
          EXPECT_TRUE(same_bits(got, ref)) << "block " << B << " threads " << threads << " " << describe(p);
        }
        for (float d : ref.mm) (std::isnan(d) ? without : with_depth)++;
      }
    }
  EXPECT_GT(with_depth, 1000);  // the views have samples
  EXPECT_GT(without, 100);      // and pixels without
}

// Two equal bright slabs across the x axis, 20 voxels apart: a view along x gives, through them, the depth of the
// nearer one (which one it is depends on the direction), as viewer_distance measures it.
TEST(Depth, TheNearestOfEqualMaximaGivesThePixel) {
  Volume v;
  v.dims = {41, 9, 9};
  v.spacing = {1, 1, 1};
  v.allocate("volume");
  for (int64_t z = 0; z < 9; ++z)
    for (int64_t y = 0; y < 9; ++y)
      for (int64_t x = 0; x < 41; ++x)
        v.raw[v.index(x, y, z)] = (x == 10 || x == 30) && y >= 2 && y <= 6 && z >= 2 && z <= 6 ? 1000 : 100;
  v.update_range();
  const Renderer r(v, {EngineLevel::Parallel, 8, 1});
  int checked = 0;
  for (double az : {0.0, 90.0, 180.0, 270.0}) {
    ViewParams p;
    p.azimuth = az;
    p.width = p.height = 9;
    p.pixel_size = 1;
    const View view = r.view(p);
    const ViewSetup& s = view.setup();
    if (std::abs(std::abs(s.cam.f[0]) - 1) > 1e-9) continue;  // not along x
    const Image img = r.render(view).image;
    const DepthImage d = r.depth(view, img);
    const size_t centre = size_t(4) * 9 + 4;
    ASSERT_EQ(img.raw[centre], v.raw[v.index(10, 4, 4)]);
    const double a[3] = {10, 4, 4}, b[3] = {30, 4, 4};
    const double want = std::min(viewer_distance(s, a), viewer_distance(s, b));
    EXPECT_NEAR(d.mm[centre], want, 1e-4) << "azimuth " << az;
    EXPECT_NEAR(std::max(viewer_distance(s, a), viewer_distance(s, b)) - want, 20.0, 1e-9);
    ++checked;
  }
  EXPECT_EQ(checked, 2);
}

TEST(Depth, OtherModesAndSizesAreRefusedByName) {
  const Volume v = make_phantom({20, 20, 20});
  const Renderer r(v, {EngineLevel::Parallel, 8, 1});
  ViewParams p;
  p.mode = Mode::Aip;
  const View aip = r.view(p);
  try {
    r.depth(aip, r.render(aip).image);
    ADD_FAILURE() << "an AIP had a depth";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "mode") << e.what();
  }
  try {
    render_depth_reference(v, aip.setup());
    ADD_FAILURE() << "an AIP had a reference depth";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "mode") << e.what();
  }
  p.mode = Mode::Mip;
  const View mip = r.view(p);
  Image small = r.render(mip).image;
  small.raw.pop_back();
  try {
    r.depth(mip, small);
    ADD_FAILURE() << "took an image of another size";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "image") << e.what();
  }
}
