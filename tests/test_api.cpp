// The public library API (include/mipcast/): the renderer against the reference renderer, buffers, views,
// statistics, cancellation, errors, and encoding to memory. Only public headers are used here.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include "mipcast/encode.hpp"
#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/window.hpp"
#include "test_util.hpp"

namespace mipcast {
namespace {

using test::expect_same;

std::vector<ViewParams> api_views(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<ViewParams> out;
  const Mode modes[] = {Mode::Mip, Mode::MinIp, Mode::Aip};
  for (int i = 0; i < n; ++i) {
    ViewParams p = test::random_camera(rng, i, 40);
    p.mode = modes[i % 3];
    if (i % 4 == 1) p.slab = 6;
    out.push_back(p);
  }
  return out;
}

TEST(Api, RendererMatchesReferenceFromVolumeAndFromBuffers) {
  const Volume v = make_phantom({33, 29, 26}, {0.8, 0.9, 1.3});
  // The same voxels as a caller's int16 buffer (values) and the volume moved in.
  std::vector<int16_t> values(v.raw.size());
  for (size_t i = 0; i < v.raw.size(); ++i) values[i] = int16_t(v.value(v.raw[i]));
  VolumeBuffer buf{values.data(), ScalarType::I16, v.dims, v.spacing, values.size() * 2, {}};
  const Renderer from_volume(v, {EngineLevel::Parallel, 12, 2});
  const Renderer from_buffer(buf, {EngineLevel::Parallel, 9, 2});
  Volume moved = v;
  const Renderer from_moved(std::move(moved), {EngineLevel::Skipping, 16, 1});
  EXPECT_EQ(from_buffer.info().min_raw, v.min_raw);
  EXPECT_EQ(from_buffer.info().max_raw, v.max_raw);
  EXPECT_EQ(from_buffer.info().type, ValueType::I16);
  VolumeBuffer scaled = buf;
  scaled.map = ValueMap{0.5, -10, false};
  const Renderer from_scaled(scaled, {EngineLevel::Parallel, 9, 1});
  EXPECT_EQ(from_scaled.info().map.slope, 0.5);
  EXPECT_EQ(from_scaled.info().min_physical(), v.value(v.min_raw) * 0.5 - 10);
  EXPECT_EQ(from_scaled.render(from_scaled.view({})).image.map.intercept, -10);
  for (const ViewParams& p : api_views(30, 7)) {
    const Image ref = render_reference(v, make_view(v.dims, v.spacing, p));
    expect_same(from_volume.render(from_volume.view(p)).image, ref, "volume");
    expect_same(from_buffer.render(from_buffer.view(p)).image, ref, "buffer");
    expect_same(from_moved.render(from_moved.view(p)).image, ref, "moved");
  }
}

TEST(Api, EightAndSixteenBitUnsignedBuffers) {
  const std::array<int64_t, 3> dims{17, 13, 11};
  std::vector<uint8_t> u8(size_t(dims[0] * dims[1] * dims[2]));
  std::vector<uint16_t> u16(u8.size());
  for (size_t i = 0; i < u8.size(); ++i) u8[i] = uint8_t((i * 2654435761u) >> 13), u16[i] = uint16_t(i * 40503u);
  for (bool wide : {false, true}) {
    VolumeBuffer b{wide ? static_cast<const void*>(u16.data()) : u8.data(),
                   wide ? ScalarType::U16 : ScalarType::U8,
                   dims,
                   {1, 1.1, 0.9},
                   u8.size() * (wide ? 2 : 1),
                   {}};
    const Volume copy = to_volume(b);
    const Renderer r(b, {EngineLevel::Parallel, 5, 2});
    for (const ViewParams& p : api_views(12, 11)) {
      const RenderResult res = r.render(r.view(p));
      expect_same(res.image, render_reference(copy, make_view(copy.dims, copy.spacing, p)), scalar_type_name(b.type));
      EXPECT_EQ(res.image.type, ValueType::U16);
    }
  }
}

TEST(Api, BadBuffersAreRefusedNamingTheProblem) {
  std::vector<uint16_t> data(8 * 8 * 8);
  auto refused = [](const VolumeBuffer& b, const std::string& what) {
    try {
      Renderer r(b);
      ADD_FAILURE() << "accepted: " << what;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  refused({nullptr, ScalarType::U16, {8, 8, 8}, {1, 1, 1}, 1024, {}}, "no data");
  refused({data.data(), ScalarType::U16, {8, 8, 8}, {1, 1, 1}, 1000, {}}, "holds 1000 bytes");
  refused({data.data(), ScalarType::U16, {8, 1, 8}, {1, 1, 1}, 1024, {}}, "at least 2 voxels");
  refused({data.data(), ScalarType::U16, {8, 8, 8}, {1, 0, 1}, 1024, {}}, "spacing");
  refused({data.data(), ScalarType::U16, {8, 8, 8}, {1, 1, 1}, 1024, ValueMap{0, 1, false}}, "value map");
  // Past an explicit memory limit: a MemoryError, and nothing global changed.
  RendererOptions small;
  small.memory_limit = 1000;
  EXPECT_THROW(Renderer(VolumeBuffer{data.data(), ScalarType::U16, {8, 8, 8}, {1, 1, 1}, 1024, {}}, small),
               MemoryError);
  EXPECT_NO_THROW(Renderer(VolumeBuffer{data.data(), ScalarType::U16, {8, 8, 8}, {1, 1, 1}, 1024, {}}));
}

TEST(Api, ErrorsNameParametersNotFlags) {
  const Renderer r(make_phantom({12, 12, 12}));
  auto parameter_of = [&](const std::function<void()>& f) -> std::string {
    try {
      f();
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).find("--"), std::string::npos) << e.what();
      return e.parameter().empty() ? e.what() : e.parameter();
    }
    return "no error";
  };
  ViewParams p;
  p.zoom = -1;
  EXPECT_EQ(parameter_of([&] { r.view(p); }), "zoom");
  p = {};
  p.width = 20000;
  p.height = 10;
  EXPECT_EQ(parameter_of([&] { r.view(p); }), "size");
  EXPECT_EQ(parameter_of([&] { Renderer(make_phantom({12, 12, 12}), {EngineLevel::Parallel, 3, 1}); }), "block");
  EXPECT_EQ(parameter_of([&] { Renderer(make_phantom({12, 12, 12}), {EngineLevel::Parallel, 8, 5000}); }), "threads");
  RendererOptions o;
  o.simd_target = "NO_SUCH_TARGET";
  EXPECT_EQ(parameter_of([&] { Renderer(make_phantom({12, 12, 12}), o); }), "simd target");
  EXPECT_EQ(parameter_of([] { parse_level("fast"); }), "engine level");
  RenderControl c;
  c.threads = -1;
  EXPECT_EQ(parameter_of([&] { r.render(r.view({}), c); }), "threads");
}

// A value that its companion parameter would leave unused is refused by the library, naming the value's parameter.
TEST(Api, CompanionRulesNameTheirParameter) {
  const Renderer r(make_phantom({12, 12, 12}));
  auto refused = [&](const ViewParams& p, const std::string& parameter, const std::string& detail) {
    try {
      r.view(p);
      ADD_FAILURE() << parameter << ": accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.parameter(), parameter) << e.what();
      EXPECT_NE(e.detail().find(detail), std::string::npos) << e.what();
    }
  };
  ViewParams p;
  p.slab_offset = 3;
  refused(p, "slab offset", "needs a slab");
  p.slab = 4;
  EXPECT_NO_THROW(r.view(p));
  p = {};
  p.distance = 50;
  refused(p, "distance", "needs a perspective camera");
  p.perspective = 30;
  EXPECT_NO_THROW(r.view(p));
  p.zoom_fit = true;
  refused(p, "zoom", "perspective");
  p.zoom_fit = false;
  p.pixel_size = 0.5;
  refused(p, "pixel size", "perspective");
  p = {};
  p.oversample = 2;
  refused(p, "oversample", "needs trilinear sampling");
  p.sampling = Sampling::Trilinear;
  EXPECT_NO_THROW(r.view(p));
  p = {};
  p.crop = true;
  p.crop_box = {{5, 0, 0}, {2, 11, 11}};
  refused(p, "crop", "X0 must not exceed X1");
  p.crop_box = {{0, -1, 0}, {11, 11, 11}};
  refused(p, "crop", "Y0 = -1 is below 0");
  p.crop_box = {{0, 0, 0}, {11, 11, 12}};
  refused(p, "crop", "Z1 = 12 is outside the volume (indices 0..11)");
}

// One rule for each schedule range, and the schedule resolved once: the level's, or the override.
TEST(Api, ScheduleRangesAndResolution) {
  for (int b : {kMinBlock, kDefaultBlock, kMaxBlock}) EXPECT_NO_THROW(check_block_edge(b));
  for (int b : {kMinBlock - 1, kMaxBlock + 1}) {
    try {
      check_block_edge(b);
      ADD_FAILURE() << "block edge " << b << " accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.parameter(), "block");
    }
  }
  EXPECT_NO_THROW(check_threads(0));
  EXPECT_NO_THROW(check_threads(kMaxThreads));
  for (int t : {-1, kMaxThreads + 1}) {
    try {
      check_threads(t);
      ADD_FAILURE() << t << " threads accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.parameter(), "threads");
    }
  }
  RendererOptions o(EngineLevel::Skipping, 16, 3);
  const Schedule s = resolve_schedule(o);
  EXPECT_TRUE(s.bricked && s.simd && s.skipping && !s.exchange);
  EXPECT_EQ(s.block, 16);
  EXPECT_EQ(s.threads, 1);
  Schedule forced;
  forced.block = 8;
  forced.skipping = false;
  o.schedule = forced;
  EXPECT_EQ(resolve_schedule(o).block, 8);
  EXPECT_FALSE(resolve_schedule(o).skipping);
  o.schedule->block = 300;
  EXPECT_THROW(check_renderer_options(o), Error);
}

// Parts follow the resolved schedule: a bricked override of the simple level takes parts, and its block edge.
TEST(Api, PartsFollowTheScheduleOverride) {
  const Volume v = make_phantom({20, 18, 16});
  RendererOptions o(EngineLevel::Simple);
  Schedule s;
  s.block = 8;
  o.schedule = s;
  const auto planes = split_planes(v.dims, 2, 2, o);
  size_t next = 0;
  const Renderer parts = Renderer::from_parts(
      [&](Volume& part, PartPlace& place) {
        if (next == planes.size()) return false;
        const auto [z0, z1] = planes[next++];
        part = Volume();
        part.dims = {v.dims[0], v.dims[1], z1 - z0 + 1};
        part.spacing = v.spacing;
        part.type = v.type;
        part.map = v.map;
        const size_t slice = size_t(v.dims[0] * v.dims[1]);
        part.raw.assign(v.raw.begin() + ptrdiff_t(size_t(z0) * slice),
                        v.raw.begin() + ptrdiff_t(size_t(z1 + 1) * slice));
        place = PartPlace{v.dims, {0, 0, z0}};
        return true;
      },
      o);
  EXPECT_EQ(parts.schedule().block, 8);
  const Renderer whole(v);
  ViewParams p;
  p.azimuth = 30;
  p.elevation = 20;
  expect_same(parts.render(parts.view(p)).image, whole.render(whole.view(p)).image, "parts");
  o.schedule->bricked = false;
  o.level = EngineLevel::Parallel;
  EXPECT_THROW(Renderer::from_parts([](Volume&, PartPlace&) { return false; }, o), Error);
}

TEST(Api, ViewsBelongToTheirRenderer) {
  const Volume v = make_phantom({12, 12, 12});
  const Renderer a(v), b(v);
  const View va = a.view({});
  EXPECT_NO_THROW(a.render(va));
  EXPECT_THROW(b.render(va), Error);
  std::vector<uint16_t> out(size_t(va.width()) * size_t(va.height()));
  EXPECT_THROW(b.render_into(va, out), Error);
}

TEST(Api, ReducedRenderersHoldTheLargestSmallestOrMeanOfTheVoxelsTheyCover) {
  // Signed values, odd sizes (partial cells at the faces) and small blocks (cells across block boundaries).
  const Volume v = test::hashed_volume({13, 10, 7}, {0.7, 0.9, 1.5}, ValueType::I16);
  const Renderer full(v, RendererOptions{EngineLevel::Parallel, 4, 2});
  for (const int f : {2, 4})
    for (const Mode m : {Mode::Mip, Mode::MinIp, Mode::Aip}) {
      Volume w;
      w.type = v.type;
      w.map = v.map;
      for (size_t a = 0; a < 3; ++a) {
        w.dims[a] = (v.dims[a] + f - 1) / f;
        w.spacing[a] = v.spacing[a] * f;
      }
      w.allocate("expected");
      for (int64_t k = 0; k < w.dims[2]; ++k)
        for (int64_t j = 0; j < w.dims[1]; ++j)
          for (int64_t i = 0; i < w.dims[0]; ++i) {
            // Cells centred on the volume: factor 4 makes 13 voxels 4 cells of 4 starting at voxel -1.
            const int64_t c[3] = {i, j, k};
            std::vector<uint16_t> cell;
            for (int64_t z = 0; z < v.dims[2]; ++z)
              for (int64_t y = 0; y < v.dims[1]; ++y)
                for (int64_t x = 0; x < v.dims[0]; ++x) {
                  const int64_t at[3] = {x, y, z};
                  bool in = true;
                  for (size_t a = 0; a < 3; ++a) in = in && (at[a] + ((w.dims[a] * f - v.dims[a]) / 2)) / f == c[a];
                  if (in) cell.push_back(v.at(x, y, z));
                }
            uint64_t sum = 0;
            for (const uint16_t c : cell) sum += c;
            w.raw[w.index(i, j, k)] = m == Mode::Mip     ? *std::max_element(cell.begin(), cell.end())
                                      : m == Mode::MinIp ? *std::min_element(cell.begin(), cell.end())
                                                         : uint16_t((sum + cell.size() / 2) / cell.size());
          }
      w.update_range();
      const Renderer want(w), got = full.reduced(f, m);
      EXPECT_EQ(got.info().dims, w.dims);
      EXPECT_EQ(got.info().spacing, w.spacing);
      EXPECT_EQ(got.info().type, want.info().type);
      EXPECT_EQ(got.info().min_raw, want.info().min_raw);
      EXPECT_EQ(got.info().max_raw, want.info().max_raw);
      EXPECT_EQ(reduced_pad(13, f), f == 2 ? 0 : 1);
      for (ViewParams p : api_views(6, 11)) {
        p.mode = m;
        expect_same(got.render(got.view(p)).image, want.render(want.view(p)).image,
                    "factor " + std::to_string(f) + " mode " + std::to_string(int(m)));
      }
    }
  EXPECT_THROW(full.reduced(3, Mode::Mip), Error);
  EXPECT_THROW(Renderer(make_phantom({12, 12, 4})).reduced(4, Mode::Mip), Error);  // one plane left along z
}

TEST(Api, RenderIntoACallersBufferAndItsStatistics) {
  const Volume v = make_phantom({40, 36, 30});
  const Renderer r(v, {EngineLevel::Parallel, 8, 2});
  ViewParams p;
  p.azimuth = 30;
  p.elevation = 20;
  p.width = 37;
  p.height = 31;
  const View view = r.view(p);
  std::vector<uint16_t> out(size_t(37 * 31) + 5, 7);
  const RenderStats s = r.render_into(view, out);
  const Image ref = render_reference(v, view.setup());
  EXPECT_TRUE(std::equal(ref.raw.begin(), ref.raw.end(), out.begin()));
  EXPECT_EQ(out.back(), 7);  // nothing written past the image
  EXPECT_GT(s.samples, 0u);
  EXPECT_GT(s.blocks_cast, 0u);
  EXPECT_GE(s.seconds, 0.0);
  // No skipping: every block's samples are taken; at least one sample per pixel that has one.
  RendererOptions noskip;
  Schedule sc = schedule_of(EngineLevel::Parallel, 8, 2);
  sc.skipping = false;
  noskip.schedule = sc;
  const Renderer plain(v, noskip);
  const RenderStats all = plain.render_into(plain.view(p), out);
  EXPECT_GE(all.samples, s.samples);
  EXPECT_EQ(all.blocks_cast + all.blocks_skipped, 5u * 5u * 4u);  // ceil((n - 1) / 8) blocks per axis
  std::vector<uint16_t> small(10);
  EXPECT_THROW(r.render_into(view, small), Error);
}

TEST(Api, CancelledRenderThrowsAndTheRendererStaysUsable) {
  const Volume v = make_phantom({64, 64, 64});
  const Renderer r(v, {EngineLevel::Parallel, 8, 2});
  const View view = r.view({});
  std::atomic<bool> cancel{true};
  RenderControl c;
  c.cancel = &cancel;
  EXPECT_THROW(r.render(view, c), CancelledError);
  cancel = false;
  expect_same(r.render(view, c).image, render_reference(v, view.setup()), "after cancel");
}

TEST(Api, ConcurrentRendersOfOneRenderer) {
  const Volume v = make_phantom({48, 40, 36});
  const Renderer r(v, {EngineLevel::Parallel, 12, 2});
  const std::vector<ViewParams> views = api_views(16, 5);
  std::vector<Image> got(views.size());
  std::vector<std::thread> ts;
  for (int t = 0; t < 4; ++t)
    ts.emplace_back([&, t] {
      for (size_t i = size_t(t); i < views.size(); i += 4) got[i] = r.render(r.view(views[i])).image;
    });
  for (auto& t : ts) t.join();
  for (size_t i = 0; i < views.size(); ++i)
    expect_same(got[i], render_reference(v, make_view(v.dims, v.spacing, views[i])), "thread");
}

TEST(Api, EncodesPngAndNpyToMemory) {
  Image img;
  img.width = 3;
  img.height = 2;
  img.type = ValueType::I16;
  img.raw = {0, 32768, 65535, 1, 2, 3};
  const std::string npy = encode_npy(img);
  ASSERT_GT(npy.size(), 12u);
  EXPECT_EQ(npy.substr(0, 6), "\x93NUMPY");
  EXPECT_NE(npy.find("'<i2'"), std::string::npos);
  EXPECT_NE(npy.find("(2, 3)"), std::string::npos);
  int16_t last;
  std::memcpy(&last, npy.data() + npy.size() - 2, 2);
  EXPECT_EQ(last, 3 - 32768);
  const std::vector<uint8_t> gray = window_image(img, Window{0, 100});
  const std::string png = encode_png(3, 2, gray);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  EXPECT_THROW(encode_png(3, 3, gray), Error);  // fewer values than pixels
  EXPECT_THROW(encode_png(0, 3, gray), Error);
}

}  // namespace
}  // namespace mipcast

namespace mipcast {
namespace {

// The library's messages speak of parameters; only the CLI knows its flags.
TEST(Api, LibrarySourcesNameNoCommandLineFlags) {
  const std::filesystem::path root = std::filesystem::path(MIPCAST_SOURCE_DIR);
  int files = 0;
  for (const char* dir : {"src/render", "src/volume", "src/image", "src/io", "include/mipcast"})
    for (const auto& e : std::filesystem::recursive_directory_iterator(root / dir)) {
      if (!e.is_regular_file()) continue;
      ++files;
      std::ifstream in(e.path());
      std::string line;
      for (int n = 1; std::getline(in, line); ++n) {
        const size_t quote = line.find('"'), comment = line.find("//");
        if (quote == std::string::npos || (comment != std::string::npos && comment < quote)) continue;
        const size_t flag = line.find("--", quote);
        if (flag != std::string::npos && flag + 2 < line.size() && std::islower(line[flag + 2]))
          ADD_FAILURE() << e.path().string() << ":" << n << ": " << line;
      }
    }
  EXPECT_GT(files, 20);
}

TEST(Api, RawHistogramCountsEachVoxelOnce) {
  // Odd sizes and blocks that do not divide them (the last block of an axis owns its last plane), signed and unsigned.
  for (const ValueType t : {ValueType::I16, ValueType::U16}) {
    const Volume v = test::hashed_volume({13, 10, 7}, {0.7, 0.9, 1.5}, t);
    const VolumeInfo info = volume_info(v);
    std::vector<uint64_t> want(size_t(info.max_raw - info.min_raw) + 1, 0);
    for (const uint16_t r : v.raw) ++want[size_t(r - info.min_raw)];
    for (const int block : {4, 5, 16}) {
      const Renderer r(v, RendererOptions{EngineLevel::Parallel, block, 2});
      ASSERT_EQ(r.info().min_raw, info.min_raw);
      EXPECT_EQ(r.raw_histogram(), want) << block;
    }
  }
  const Renderer simple(make_phantom({8, 8, 8}), RendererOptions{EngineLevel::Simple});
  EXPECT_THROW(simple.raw_histogram(), Error);
}

}  // namespace
}  // namespace mipcast
