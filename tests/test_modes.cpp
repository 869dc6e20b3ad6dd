// Projection modes, slabs and crop boxes: hand-checkable cases, and every schedule against the reference
// renderer bit for bit over random views with random slabs and crops.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/reference.hpp"
#include "render/reducer.hpp"
#include "src/render/engine.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::describe;
using mipcast::test::expect_same;
using mipcast::test::random_views;

namespace {

const Mode kModes[] = {Mode::Mip, Mode::MinIp, Mode::Aip};

// A volume whose voxel centres fall exactly on pixel centres in the front view (azimuth 0, elevation 0) at
// pixel size 1: pixel (c, r) looks along y through voxels (c, *, nz - 1 - r).
ViewParams front_view(const Volume& v) {
  ViewParams p;
  p.width = int(v.dims[0]);
  p.height = int(v.dims[2]);
  p.pixel_size = 1;
  return p;
}

Volume filled(std::array<int64_t, 3> dims, ValueType type, int32_t (*value)(int64_t, int64_t, int64_t)) {
  Volume v;
  v.dims = dims;
  v.type = type;
  v.allocate("test");
  for (int64_t k = 0; k < dims[2]; ++k)
    for (int64_t j = 0; j < dims[1]; ++j)
      for (int64_t i = 0; i < dims[0]; ++i) v.raw[v.index(i, j, k)] = v.to_raw(value(i, j, k));
  v.update_range();
  return v;
}

std::vector<Image> render_everywhere(const Volume& v, const ViewSetup& view) {
  std::vector<Image> out{render_reference(v, view)};
  for (EngineLevel l : {EngineLevel::Blocked, EngineLevel::Superscalar, EngineLevel::Parallel})
    out.push_back(Engine(v, {l, 8, 2}).render(view));
  return out;
}

}  // namespace

TEST(Modes, NamesRoundTrip) {
  for (Mode m : kModes) EXPECT_EQ(parse_mode(mode_name(m)), m);
  EXPECT_THROW(parse_mode("max"), Error);
}

TEST(Modes, MeanRoundsHalfAwayFromZero) {
  const VolumeRange i16{0, 65535, 32768};
  auto mean = [&](std::initializer_list<int32_t> values, const VolumeRange& r) {
    SumCount a;
    for (int32_t v : values) MeanReducer::add(a, uint16_t(v + r.bias));
    return int32_t(MeanReducer::finish(a, r)) - r.bias;
  };
  EXPECT_EQ(mean({-3, -2}, i16), -3);
  EXPECT_EQ(mean({2, 3}, i16), 3);
  EXPECT_EQ(mean({-1, 0, 0}, i16), 0);
  EXPECT_EQ(mean({-1, -1, 0}, i16), -1);
  EXPECT_EQ(mean({-1000, 1000}, i16), 0);
  EXPECT_EQ(mean({65535, 65534}, VolumeRange{0, 65535, 0}), 65535);
  EXPECT_EQ(MeanReducer::finish(SumCount{}, VolumeRange{7, 9, 0}), 7);  // no sample: the volume's minimum
}

TEST(Modes, ThinSlabIsThePlanesResample) {
  // Slab thinner than the plane spacing, centred on plane j0: every mode gives that plane's voxels.
  const Volume v = test::hashed_volume({15, 11, 9}, {1, 1, 1}, ValueType::I16);
  for (Mode mode : kModes)
    for (int64_t j0 : {0, 4, 10}) {
      ViewParams p = front_view(v);
      p.mode = mode;
      p.slab = 0.6;
      p.slab_offset = double(j0) - 5.0;  // plane j0 is at y = j0 - C_y
      const ViewSetup view = make_view(v.dims, v.spacing, p);
      for (const Image& img : render_everywhere(v, view))
        for (int r = 0; r < p.height; ++r)
          for (int c = 0; c < p.width; ++c)
            ASSERT_EQ(img.raw[size_t(r) * p.width + c], v.at(c, j0, v.dims[2] - 1 - r))
                << mode_name(mode) << " j0 " << j0 << " pixel " << c << "," << r;
    }
}

TEST(Modes, CropToOneVoxelColumn) {
  const Volume v = test::hashed_volume({13, 10, 12}, {1, 1, 1}, ValueType::U16);
  for (Mode mode : kModes) {
    ViewParams p = front_view(v);
    p.mode = mode;
    p.crop = true;
    p.crop_box.lo = {5, 3, 0};
    p.crop_box.hi = {5, 3, 11};
    const ViewSetup view = make_view(v.dims, v.spacing, p);
    const uint16_t none = mode == Mode::MinIp ? v.max_raw : v.min_raw;
    for (const Image& img : render_everywhere(v, view))
      for (int r = 0; r < p.height; ++r)
        for (int c = 0; c < p.width; ++c)
          ASSERT_EQ(img.raw[size_t(r) * p.width + c], c == 5 ? v.at(5, 3, 11 - r) : none)
              << mode_name(mode) << " pixel " << c << "," << r;
  }
}

TEST(Modes, MinIpOfConstantVolumeIsTheConstant) {
  const Volume v = filled({20, 17, 14}, ValueType::I16, [](int64_t, int64_t, int64_t) { return -437; });
  ViewParams p;
  p.mode = Mode::MinIp;
  p.width = p.height = 40;
  for (double az : {0.0, 33.0, 120.0})
    for (double el : {0.0, -25.0, 70.0}) {
      p.azimuth = az;
      p.elevation = el;
      for (const Image& img : render_everywhere(v, make_view(v.dims, v.spacing, p)))
        for (size_t i = 0; i < img.raw.size(); ++i) ASSERT_EQ(img.value(int(i % 40), int(i / 40)), -437);
    }
}

TEST(Modes, AipOfRampAlongTheRayIsItsMean) {
  // value = 100 + 3 j along the viewing direction y: the mean over j = a..b is 100 + 3 (a + b) / 2.
  const Volume v = filled({9, 21, 7}, ValueType::U16, [](int64_t, int64_t j, int64_t) { return int32_t(100 + 3 * j); });
  ViewParams p = front_view(v);
  p.mode = Mode::Aip;
  for (const Image& img : render_everywhere(v, make_view(v.dims, v.spacing, p)))
    for (uint16_t px : img.raw) ASSERT_EQ(px, 130);
  // A slab over planes 2..9 (y = j - 10 in -8..-1): mean 100 + 3 * 5.5 = 116.5, rounded away from zero to 117.
  p.slab = 7.5;
  p.slab_offset = -4.5;
  for (const Image& img : render_everywhere(v, make_view(v.dims, v.spacing, p)))
    for (uint16_t px : img.raw) ASSERT_EQ(px, 117);
}

TEST(Modes, DistantNarrowPerspectiveApproachesParallel) {
  const Volume v = make_phantom({40, 34, 28}, {0.9, 1.0, 1.3});
  for (Mode mode : kModes) {
    ViewParams par;
    par.mode = mode;
    par.azimuth = 37;
    par.elevation = 21;
    par.width = 60;
    par.height = 50;
    const ViewSetup pv = make_view(v.dims, v.spacing, par);
    ViewParams per = par;
    per.distance = 1e6;  // mm; the field of view that gives the parallel pixel size at the centre
    per.perspective = 2 * std::atan(pv.pixel * 60 / 2 / per.distance) * 180 / M_PI;
    const Image a = render_reference(v, pv), b = render_reference(v, make_view(v.dims, v.spacing, per));
    size_t far = 0;
    for (size_t i = 0; i < a.raw.size(); ++i) far += std::abs(int(a.raw[i]) - int(b.raw[i])) > 1;
    EXPECT_LE(far, a.raw.size() / 200) << mode_name(mode);  // rays at the box's edges may gain or lose a sample
    expect_same(Engine(v, {EngineLevel::Parallel, 8, 2}).render(make_view(v.dims, v.spacing, per)), b, mode_name(mode));
  }
}

TEST(Modes, PerspectiveEyeInsideTheVolumeSeesOnlyAhead) {
  // A ramp along y seen from inside: the eye at y = 0 (the centre) looking toward +y sees only values ahead.
  const Volume v = filled({15, 21, 15}, ValueType::U16, [](int64_t, int64_t j, int64_t) { return int32_t(10 * j); });
  ViewParams p;
  p.perspective = 60;
  p.distance = 1e-3;
  p.width = p.height = 9;
  for (Mode mode : {Mode::MinIp, Mode::Mip}) {
    p.mode = mode;
    const ViewSetup view = make_view(v.dims, v.spacing, p);
    for (const Image& img : render_everywhere(v, view)) {
      // The central ray runs along +y from j = 10: its MinIP is j = 10 (100), its MIP j = 20 (200).
      EXPECT_EQ(img.raw[4 * 9 + 4], mode == Mode::MinIp ? 100 : 200);
      if (mode == Mode::MinIp) {
        for (uint16_t px : img.raw) EXPECT_GE(px, 100);
      }
    }
  }
}

TEST(Modes, CropAndSlabParametersAreChecked) {
  const std::array<int64_t, 3> dims{10, 10, 10};
  ViewParams p;
  p.crop = true;
  p.crop_box.lo = {0, 0, 0};
  p.crop_box.hi = {9, 10, 9};
  EXPECT_THROW(make_view(dims, {1, 1, 1}, p), Error);
  p.crop_box.hi = {9, 9, 9};
  p.crop_box.lo = {0, 5, 0};
  p.crop_box.hi = {9, 4, 9};
  EXPECT_THROW(make_view(dims, {1, 1, 1}, p), Error);
  p.crop = false;
  p.slab = -1;
  EXPECT_THROW(make_view(dims, {1, 1, 1}, p), Error);
  p.slab = std::nan("");
  EXPECT_THROW(make_view(dims, {1, 1, 1}, p), Error);
}

TEST(Modes, EveryScheduleMatchesReferenceOnRandomViews) {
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
        // Switches on their own: skipping with scalar kernels, threads without the exchange.
        Schedule s;
        s.block = B;
        s.simd = false;
        s.threads = 2;
        EngineOptions o;
        o.schedule = s;
        engines.push_back(std::make_unique<Engine>(v, o));
        s.simd = true;
        s.exchange = false;
        o.schedule = s;
        engines.push_back(std::make_unique<Engine>(v, o));
        for (const ViewParams& p : random_views(sh.dims, sh.spacing, mode, B == 7 ? 50 : 12,
                                                uint32_t(B * 7919 + sh.dims[0] + int(mode) * 31))) {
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

TEST(Modes, EverySimdTargetMatchesReference) {
  const Volume v = make_phantom({41, 35, 30}, {0.8, 0.8, 1.2});
  for (const std::string& target : simd_targets()) {
    for (Mode mode : kModes) {
      EngineOptions o{EngineLevel::Skipping, 16, 1};
      o.simd_target = target;
      Engine e(v, o);
      for (const ViewParams& p : random_views(v.dims, v.spacing, mode, 20, 123)) {
        const ViewSetup view = make_view(v.dims, v.spacing, p);
        expect_same(e.render(view), render_reference(v, view), target + " " + describe(p));
      }
    }
  }
}

TEST(Modes, RealDatasetMatchesReference) {
  const std::string root = test::datasets_dir();
  if (root.empty()) GTEST_SKIP() << "no ../shared/datasets";
  const Loaded ct = load_volume({root + "/lidc-idri-0001-ct-contrast/dicom"}, {});
  const Volume& v = ct.volume;
  Engine e(v, {EngineLevel::Parallel, kDefaultBlock, 2});
  for (Mode mode : kModes) {
    int n = 0;
    for (ViewParams p : random_views(v.dims, v.spacing, mode, 5, 17)) {
      p.width = p.height = 80;
      const ViewSetup view = make_view(v.dims, v.spacing, p);
      expect_same(e.render(view), render_reference(v, view), "LIDC view " + std::to_string(n++) + " " + describe(p));
    }
  }
}

TEST(Parts, SplitPlanesCoversTheVolumeOnTheBlockGrid) {
  const RendererOptions o{EngineLevel::Parallel, 16};
  for (int64_t n : {2, 17, 18, 33, 100, 376})
    for (int parts = 1; parts <= std::max<int64_t>(1, (n - 2) / 16 + 1); ++parts) {
      const auto r = split_planes({n, 5, 5}, 0, parts, o);
      ASSERT_EQ(r.size(), size_t(parts));
      EXPECT_EQ(r.front()[0], 0);
      EXPECT_EQ(r.back()[1], n - 1);
      for (size_t i = 0; i < r.size(); ++i) {
        EXPECT_EQ(r[i][0] % 16, 0);
        EXPECT_GE(r[i][1] - r[i][0], 1);
        if (i + 1 < r.size()) {
          EXPECT_EQ(r[i][1], r[i + 1][0]);  // neighbours share their boundary plane
        }
      }
    }
  EXPECT_THROW(split_planes({100, 5, 5}, 0, 8, o), Error);  // 7 block layers
  EXPECT_THROW(split_planes({100, 5, 5}, 0, 0, o), Error);
  EXPECT_THROW(split_planes({100, 5, 5}, 3, 2, o), Error);
}

TEST(Parts, ComposedPartsMatchTheReferenceOnRandomViews) {
  struct Shape {
    std::array<int64_t, 3> dims;
    std::array<double, 3> spacing;
  };
  const Shape shapes[] = {{{37, 29, 23}, {0.9, 1.1, 1.6}}, {{20, 33, 9}, {0.5, 0.5, 2.5}}, {{26, 22, 19}, {1, 1, 1}}};
  int views = 0;
  for (const Shape& sh : shapes) {
    const Volume phantom = make_phantom(sh.dims, sh.spacing);
    for (int B : {4, 7, 16})
      for (int axis = 0; axis < 3; ++axis)
        for (int parts : {2, 3}) {
          // The last shape: a constant first block layer along the axis, then a noisy ramp; each part has a range
          // of its own, and the whole's must decide the pixels and the skipping.
          Volume v = phantom;
          if (&sh == &shapes[2]) {
            v = test::hashed_volume(sh.dims, sh.spacing, ValueType::U16);
            for (int64_t k = 0; k < v.dims[2]; ++k)
              for (int64_t j = 0; j < v.dims[1]; ++j)
                for (int64_t i = 0; i < v.dims[0]; ++i) {
                  const int64_t x[3] = {i, j, k};
                  uint16_t& r = v.raw[v.index(i, j, k)];
                  r = x[axis] <= B ? 30000 : uint16_t(r % 97 + 300 * (i + j + k));
                }
            v.update_range();
          }
          RendererOptions o{EngineLevel::Parallel, B, 2};
          if (parts > (v.dims[axis] - 2) / B + 1) continue;
          std::vector<std::unique_ptr<Renderer>> renderers;
          for (const auto& r : split_planes(v.dims, axis, parts, o)) {
            PartOf whole;
            whole.place.whole_dims = v.dims;
            whole.place.origin[axis] = r[0];
            whole.min_raw = v.min_raw;
            whole.max_raw = v.max_raw;
            renderers.push_back(std::make_unique<Renderer>(test::crop_planes(v, axis, r[0], r[1]), whole, o));
          }
          for (Mode mode : kModes)
            for (const ViewParams& p :
                 random_views(sh.dims, sh.spacing, mode, 4, uint32_t(B * 131 + axis * 17 + parts + int(mode) * 7))) {
              const ViewSetup setup = make_view(v.dims, v.spacing, p);
              const Image ref = render_reference(v, setup);
              PartialImage all = renderers[0]->render_partial(renderers[0]->view(p));
              for (size_t i = 1; i < renderers.size(); ++i)
                compose(all, renderers[i]->render_partial(renderers[i]->view(p), {int(i)}));
              expect_same(renderers.back()->finish(all), ref,
                          "B=" + std::to_string(B) + " axis " + std::to_string(axis) + " parts " +
                              std::to_string(parts) + " " + describe(p));
              ++views;
            }
        }
  }
  EXPECT_GE(views, 200);
}

TEST(Parts, WholeRendererPartialsFinishToItsImage) {
  const Volume v = make_phantom({30, 26, 21}, {0.8, 0.9, 1.3});
  for (EngineLevel l : {EngineLevel::Simple, EngineLevel::Parallel}) {
    const Renderer r(v, RendererOptions{l, 8, 2});
    for (Mode mode : kModes)
      for (const ViewParams& p : random_views(v.dims, v.spacing, mode, 6, 77 + int(mode))) {
        const View view = r.view(p);
        if (mode == Mode::Aip && l == EngineLevel::Simple) {
          EXPECT_THROW(r.render_partial(view), Error);
          continue;
        }
        expect_same(r.finish(r.render_partial(view)), r.render(view).image, describe(p));
      }
  }
}

TEST(Parts, BadPartsAreRefused) {
  const Volume v = make_phantom({40, 20, 20});
  const RendererOptions o{EngineLevel::Parallel, 8, 1};
  auto part_error = [&](int64_t first, int64_t last, uint16_t lo, uint16_t hi, EngineLevel l) -> std::string {
    PartOf whole;
    whole.place.whole_dims = v.dims;
    whole.place.origin[0] = first;
    whole.min_raw = lo;
    whole.max_raw = hi;
    try {
      Renderer r(test::crop_planes(v, 0, first, last), whole, RendererOptions{l, 8, 1});
    } catch (const Error& e) {
      return e.parameter();
    }
    return "";
  };
  EXPECT_EQ(part_error(0, 16, v.min_raw, v.max_raw, EngineLevel::Parallel), "");
  EXPECT_EQ(part_error(3, 16, v.min_raw, v.max_raw, EngineLevel::Parallel), "part");                // not on the grid
  EXPECT_EQ(part_error(0, 15, v.min_raw, v.max_raw, EngineLevel::Parallel), "part");                // ends off the grid
  EXPECT_EQ(part_error(32, 39, v.min_raw, v.max_raw, EngineLevel::Parallel), "");                   // the last part
  EXPECT_EQ(part_error(0, 16, uint16_t(v.max_raw - 1), v.max_raw, EngineLevel::Parallel), "part");  // range
  EXPECT_EQ(part_error(0, 16, v.min_raw, v.max_raw, EngineLevel::Simple), "part");  // the reference level
  const Renderer r(v, o);
  PartialImage a = r.render_partial(r.view(ViewParams{}));
  ViewParams q;
  q.mode = Mode::Aip;
  EXPECT_THROW(compose(a, r.render_partial(r.view(q))), Error);
  q.mode = Mode::Mip;
  q.width = 17;
  EXPECT_THROW(compose(a, r.render_partial(r.view(q))), Error);
}
