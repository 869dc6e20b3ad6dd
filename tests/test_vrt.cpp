// Volume rendering: the fast engine gives the reference's bits over random views, transfer functions, shading,
// block sizes and thread counts; the definition composites front to back, ends rays at the documented opacity and
// skips only what adds nothing; transfer functions parse, move and refuse bad files by name.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <iostream>
#include <random>

#include "mipcast/error.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::describe;

namespace {

// A random transfer function over [lo, hi]: a few opacity points (some zero stretches), colour stops, and sometimes
// a gradient-opacity ramp.
TransferFunction random_tf(std::mt19937& rng, double lo, double hi) {
  std::uniform_real_distribution<double> unit(0, 1);
  TransferFunction tf;
  tf.name = "random";
  const int n = 2 + int(rng() % 4);
  double v = lo + (hi - lo) * 0.3 * unit(rng);
  for (int i = 0; i < n; ++i) {
    tf.opacity.push_back({v, i == 0 ? 0.0 : unit(rng) < 0.3 ? 0.0 : unit(rng)});
    v += (hi - lo) * (0.05 + 0.3 * unit(rng));
  }
  for (int i = 0; i < 3; ++i)
    tf.color.push_back({lo + (hi - lo) * (0.2 + 0.3 * i) + unit(rng), {unit(rng), unit(rng), unit(rng)}});
  if (unit(rng) < 0.3) tf.gradient_opacity = {{0, 0.2}, {50 + 200 * unit(rng), 1}};
  return tf;
}

bool same_bits(const ColorImage& a, const ColorImage& b) {
  return a.width == b.width && a.height == b.height && a.rgba.size() == b.rgba.size() &&
         std::memcmp(a.rgba.data(), b.rgba.data(), a.rgba.size() * sizeof(float)) == 0;
}

size_t first_difference(const ColorImage& a, const ColorImage& b) {
  for (size_t i = 0; i < std::min(a.rgba.size(), b.rgba.size()); ++i)
    if (std::memcmp(&a.rgba[i], &b.rgba[i], sizeof(float)) != 0) return i;
  return a.rgba.size();
}

}  // namespace

TEST(Vrt, EngineMatchesReferenceBitForBit) {
  const Volume v = make_phantom({41, 35, 30}, {0.8, 0.9, 1.2});
  std::mt19937 rng(2812);
  std::uniform_real_distribution<double> unit(0, 1);
  const std::vector<std::string> presets = {"ct-bone", "ct-angio", "ct-soft", "ct-cardiac"};
  for (int B : {4, 7, 16, 24}) {  // one sub-block of 4 voxels per block edge, two, four, six
    const Renderer fast(v, {EngineLevel::Parallel, B, 2});
    auto views = test::random_views(v.dims, v.spacing, Mode::Mip, 24, uint32_t(100 + B));
    for (size_t i = 0; i < views.size(); ++i) {
      ViewParams p = views[i];
      if (i % 3 == 1) {
        p.sampling = Sampling::Trilinear;
        p.oversample = 1 + int(i % 3);
      }
      VrtParams vp;
      vp.tf = i % 2 ? transfer_function_preset(presets[i % presets.size()]) : random_tf(rng, -1000, 1500);
      if (unit(rng) < 0.5) vp.tf = moved(vp.tf, 400 * (unit(rng) - 0.5), 0.5 + unit(rng));
      vp.shading.on = unit(rng) < 0.7;
      const View view = fast.view(p);
      const ColorImage ref = render_vrt_reference(v, view.setup(), vp);
      for (int threads : {1, 2}) {
        RenderControl c;
        c.threads = threads;
        const ColorImage got = fast.render_vrt(view, vp, c).image;
        EXPECT_TRUE(same_bits(got, ref)) << "block " << B << " threads " << threads << " " << describe(p) << " tf "
                                         << vp.tf.name << " shading " << vp.shading.on << ": first difference at float "
                                         << first_difference(got, ref);
      }
    }
  }
}

// Small opaque objects in large blocks: each block is narrowed to its sub-blocks with opacity, and the samples it
// leaves out must hold none.
TEST(Vrt, NarrowedBlocksLeaveOutOnlySamplesWithoutOpacity) {
  Volume v;
  v.dims = {70, 61, 52};
  v.spacing = {0.9, 0.8, 1.1};
  v.type = ValueType::I16;
  v.allocate("test");
  std::mt19937 rng(77);
  std::fill(v.raw.begin(), v.raw.end(), v.to_raw(-1000));
  for (int n = 0; n < 40; ++n) {  // bright cubes of 1..5 voxels, a few of them on block and sub-block borders
    const int64_t s = 1 + int64_t(rng() % 5);
    int64_t o[3];
    for (int a = 0; a < 3; ++a) o[a] = n % 4 == 0 ? 31 + int64_t(rng() % 3) : int64_t(rng() % uint32_t(v.dims[a] - s));
    const int32_t value = 300 + int32_t(rng() % 1500);
    for (int64_t z = o[2]; z < std::min(o[2] + s, v.dims[2]); ++z)
      for (int64_t y = o[1]; y < std::min(o[1] + s, v.dims[1]); ++y)
        for (int64_t x = o[0]; x < std::min(o[0] + s, v.dims[0]); ++x) v.raw[v.index(x, y, z)] = v.to_raw(value);
  }
  v.update_range();
  for (int B : {24, 32, 40}) {
    const Renderer fast(v, {EngineLevel::Parallel, B, 2});
    auto views = test::random_views(v.dims, v.spacing, Mode::Mip, 16, uint32_t(B));
    for (size_t i = 0; i < views.size(); ++i) {
      ViewParams p = views[i];
      p.crop = false;
      p.slab = p.slab_offset = 0;
      p.width = p.height = 64;
      if (i % 4 == 3) p.sampling = Sampling::Trilinear;
      VrtParams vp;
      vp.tf = transfer_function_preset(i % 2 ? "ct-bone" : "ct-angio");
      vp.shading.on = i % 3 != 0;
      const View view = fast.view(p);
      const ColorImage ref = render_vrt_reference(v, view.setup(), vp);
      const ColorImage got = fast.render_vrt(view, vp).image;
      EXPECT_TRUE(same_bits(got, ref)) << "block " << B << " " << describe(p) << ": first difference at float "
                                       << first_difference(got, ref);
    }
  }
}

// Volume rendering in parts (as --mpi renders): each part with a block layer of its neighbours for the gradients,
// its own planes rendered, the images composited in depth order; against the whole's image, over random views and
// transfer functions, parts along each axis. Not bit-exact (the order of the additions and where rays end within a
// part differ); the largest difference is printed and must stay within 1/255.
TEST(Vrt, PartsCompositedInDepthOrderMatchTheWhole) {
  const Volume v = make_phantom({37, 33, 41}, {0.9, 0.8, 1.1});
  std::mt19937 rng(515);
  std::uniform_real_distribution<double> unit(0, 1);
  const std::vector<std::string> presets = {"ct-bone", "ct-angio", "ct-soft"};
  float worst = 0;
  for (int axis = 0; axis < 3; ++axis)
    for (int parts : {2, 3}) {
      const int B = 8;
      const RendererOptions o{EngineLevel::Parallel, B, 2};
      const Renderer whole(v, o);
      std::vector<std::unique_ptr<Renderer>> rs;
      for (const auto& pl : split_planes(v.dims, axis, parts, o)) {
        const int64_t lo = std::max<int64_t>(0, pl[0] - B), hi = std::min<int64_t>(v.dims[axis] - 1, pl[1] + B);
        PartOf of;
        of.place.whole_dims = v.dims;
        of.place.origin[axis] = lo;
        of.min_raw = v.min_raw;
        of.max_raw = v.max_raw;
        of.own_axis = axis;
        of.own = {pl[0], pl[1]};
        rs.push_back(std::make_unique<Renderer>(test::crop_planes(v, axis, lo, hi), of, o));
      }
      for (ViewParams p : test::random_views(v.dims, v.spacing, Mode::Mip, 10, uint32_t(axis * 10 + parts))) {
        if (unit(rng) < 0.3) p.sampling = Sampling::Trilinear;
        VrtParams vp;
        vp.tf =
            unit(rng) < 0.5 ? transfer_function_preset(presets[rng() % presets.size()]) : random_tf(rng, -1000, 1500);
        vp.shading.on = unit(rng) < 0.7;
        const View view = whole.view(p);
        const ColorImage want = whole.render_vrt(view, vp).image;
        std::vector<ColorImage> images;
        for (const auto& r : rs) images.push_back(r->render_vrt(r->view(p), vp).image);
        std::vector<const ColorImage*> ptrs;
        for (const ColorImage& im : images) ptrs.push_back(&im);
        const ColorImage got = compose_vrt_parts(view.setup(), axis, ptrs);
        ASSERT_EQ(got.rgba.size(), want.rgba.size());
        float most = 0;
        for (size_t i = 0; i < got.rgba.size(); ++i) most = std::max(most, std::fabs(got.rgba[i] - want.rgba[i]));
        worst = std::max(worst, most);
        EXPECT_LE(most, 1.0f / 255) << "axis " << axis << " parts " << parts << " " << describe(p) << " tf "
                                    << vp.tf.name;
      }
    }
  std::cout << "largest difference from the whole: " << worst << " (" << worst * 255 << " / 255)\n";
  EXPECT_GT(worst, 0.0f);  // the composition is not the whole's arithmetic; a zero would mean no parts took part
}

// A part renderer without its neighbours' layers cannot shade its boundaries, and one with them renders volume
// rendering only (its projections would count the neighbours' samples).
TEST(Vrt, APartsRendererRefusesVolumeRendering) {
  const std::array<int64_t, 3> dims{40, 20, 20};
  const Volume whole_volume = make_phantom(dims);
  PartOf whole;
  whole.place.whole_dims = dims;
  whole.min_raw = whole_volume.min_raw;
  whole.max_raw = whole_volume.max_raw;
  const Renderer part(make_phantom(dims, {1, 1, 1}, {0, 16}), whole, RendererOptions{EngineLevel::Parallel, 8, 1});
  VrtParams vp;
  vp.tf = transfer_function_preset("ct-bone");
  try {
    part.render_vrt(part.view(ViewParams{}), vp);
    ADD_FAILURE() << "rendered a part";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "volume") << e.what();
  }
  // Planes 0..24 of 40 along z stored, 0..16 its own: volume rendering only.
  const std::array<int64_t, 3> tall{20, 20, 40};
  PartOf with_layer;
  with_layer.place.whole_dims = tall;
  with_layer.min_raw = whole.min_raw;
  with_layer.max_raw = whole.max_raw;
  with_layer.own_axis = 2;
  with_layer.own = {0, 16};
  const Renderer layered(make_phantom(tall, {1, 1, 1}, {0, 24}), with_layer,
                         RendererOptions{EngineLevel::Parallel, 8, 1});
  EXPECT_NO_THROW(layered.render_vrt(layered.view(ViewParams{}), vp));
  try {
    layered.render(layered.view(ViewParams{}));
    ADD_FAILURE() << "a part with planes beyond its own rendered a projection";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "part") << e.what();
  }
  for (const std::array<int64_t, 2> own : {std::array<int64_t, 2>{0, 12}, {0, 32}, {4, 16}}) {
    PartOf bad = with_layer;
    bad.own = own;
    try {
      const Renderer r(make_phantom(tall, {1, 1, 1}, {0, 24}), bad, RendererOptions{EngineLevel::Parallel, 8, 1});
      ADD_FAILURE() << "accepted own planes " << own[0] << ".." << own[1];
    } catch (const Error& e) {
      EXPECT_EQ(e.parameter(), "part") << e.what();
    }
  }
}
