// mipcast compare end to end: the JSON against the command's own renders (render --values) and the library's truth,
// the picture's panels against the rendered values, and bad input (one line, non-zero exit, no output files).
#include <cairo.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/window.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using mipcast::test::error_lines;
using mipcast::test::run;
using mipcast::test::RunResult;
using nlohmann::json;

namespace {

const std::string kVolume = "phantom:40x36x30";
const std::array<int64_t, 3> kDims{40, 36, 30};
const std::string kView = "--azimuth 25 --elevation 10 --size 48x40";

/// The values of a 2-D .npy file of int16 or uint16 (shape (H, W)), as written by render --values.
std::vector<double> read_npy(const fs::path& p, int& w, int& h) {
  std::ifstream in(p, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), {});
  EXPECT_GE(bytes.size(), 10u) << p;
  if (bytes.size() < 10) return {};
  const size_t header = size_t(uint8_t(bytes[8])) | size_t(uint8_t(bytes[9])) << 8;
  const std::string dict = bytes.substr(10, header);
  const bool is_signed = dict.find("'<i2'") != std::string::npos;
  EXPECT_TRUE(is_signed || dict.find("'<u2'") != std::string::npos) << dict;
  const size_t shape = dict.find("'shape': (");
  EXPECT_NE(shape, std::string::npos) << dict;
  if (shape == std::string::npos) return {};
  std::sscanf(dict.c_str() + shape, "'shape': (%d, %d)", &h, &w);
  std::vector<double> v(size_t(w) * size_t(h));
  EXPECT_EQ(bytes.size(), 10 + header + 2 * v.size()) << p;
  if (bytes.size() != 10 + header + 2 * v.size()) return {};
  for (size_t i = 0; i < v.size(); ++i) {
    uint16_t raw;
    std::memcpy(&raw, bytes.data() + 10 + header + 2 * i, 2);
    v[i] = is_signed ? double(int16_t(raw)) : double(raw);
  }
  return v;
}

/// The metrics compare documents (docs/quality.md), recomputed: a and b in the same units (here HU, slope 1).
struct Metrics {
  double max_abs = 0, mean_abs = 0, psnr = 0, over1 = 0, over5 = 0;
};
Metrics metrics(const std::vector<double>& a, const std::vector<double>& b, double range, double window_width) {
  Metrics m;
  double squares = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double e = std::abs(a[i] - b[i]);
    m.max_abs = std::max(m.max_abs, e);
    m.mean_abs += e / double(a.size());
    squares += e * e;
    m.over1 += (e > 0.01 * window_width) / double(a.size());
    m.over5 += (e > 0.05 * window_width) / double(a.size());
  }
  m.psnr = 10 * std::log10(range * range / (squares / double(a.size())));
  return m;
}

void expect_metrics(const json& j, const Metrics& m, const std::string& what) {
  EXPECT_NEAR(j["max_abs"].get<double>(), m.max_abs, 1e-9) << what;
  EXPECT_NEAR(j["mean_abs"].get<double>(), m.mean_abs, 1e-9) << what;
  EXPECT_NEAR(j["psnr_db"].get<double>(), m.psnr, 1e-9) << what;
  EXPECT_NEAR(j["over_1pct_window"].get<double>(), m.over1, 1e-12) << what;
  EXPECT_NEAR(j["over_5pct_window"].get<double>(), m.over5, 1e-12) << what;
}

/// The picture's pixel (x, y) as gray, or -1 where it is not gray.
struct Picture {
  std::unique_ptr<cairo_surface_t, decltype(&cairo_surface_destroy)> s{nullptr, cairo_surface_destroy};
  int width = 0, height = 0, stride = 0;
  const unsigned char* data = nullptr;
  explicit Picture(const fs::path& p) {
    s.reset(cairo_image_surface_create_from_png(p.c_str()));
    if (cairo_surface_status(s.get()) != CAIRO_STATUS_SUCCESS) return;
    width = cairo_image_surface_get_width(s.get());
    height = cairo_image_surface_get_height(s.get());
    stride = cairo_image_surface_get_stride(s.get());
    data = cairo_image_surface_get_data(s.get());
  }
  int gray(int x, int y) const {
    uint32_t v;
    std::memcpy(&v, data + size_t(y) * size_t(stride) + 4 * size_t(x), 4);
    const int r = (v >> 16) & 255, g = (v >> 8) & 255, b = v & 255;
    return r == g && g == b ? r : -1;
  }
};

/// Expects the panel [x, y, w, h] of the picture to show `gray` (gw pixels a row) from (x0, y0), each pixel enlarged
/// `scale` times; pixels within 3 of the crop's frame (drawn over the full images) are left out when `frame` is set.
void expect_panel(const Picture& pic, const json& panel, const std::vector<uint8_t>& gray, int gw, int x0, int y0,
                  int scale, const json* frame, const std::string& what) {
  const int px = panel[0], py = panel[1], pw = panel[2], ph = panel[3];
  ASSERT_LE(px + pw, pic.width) << what;
  ASSERT_LE(py + ph, pic.height) << what;
  int wrong = 0, checked = 0;
  for (int y = 0; y < ph; ++y)
    for (int x = 0; x < pw; ++x) {
      if (frame) {
        const int fx = (*frame)["x"].get<int>() * scale, fy = (*frame)["y"].get<int>() * scale,
                  fs = (*frame)["size"].get<int>() * scale;
        const bool near_x = x >= fx - 3 && x <= fx + fs + 2, near_y = y >= fy - 3 && y <= fy + fs + 2;
        const bool on_edge = std::abs(x - fx) <= 3 || std::abs(x - (fx + fs)) <= 3 || std::abs(y - fy) <= 3 ||
                             std::abs(y - (fy + fs)) <= 3;
        if (near_x && near_y && on_edge) continue;
      }
      const int want = gray[size_t(y0 + y / scale) * size_t(gw) + size_t(x0 + x / scale)];
      wrong += pic.gray(px + x, py + y) != want;
      ++checked;
    }
  EXPECT_GT(checked, pw * ph / 2) << what;
  EXPECT_EQ(wrong, 0) << what << ": " << wrong << " of " << checked << " pixels differ";
}

class Compare : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = mipcast::test::temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
  }
  // Expects failure with one error line mentioning `needle`, and no file written.
  void expect_failure(const std::string& args, const std::string& needle) {
    const RunResult r = run(args, dir);
    EXPECT_NE(r.status, 0) << args;
    EXPECT_EQ(error_lines(r.err), 1) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << args << "\n" << r.err;
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      EXPECT_TRUE(name == "stdout.txt" || name == "stderr.txt") << args << ": left " << name;
    }
  }
  fs::path dir;
};

}  // namespace

TEST_F(Compare, JsonMatchesTheRendersAndTheTruth) {
  const fs::path png = dir / "report.png", js = dir / "report.json";
  const RunResult r = run("compare " + kVolume + " " + kView + " --against trilinear:2 --truth-oversample 8 -o " +
                              png.string() + " --json " + js.string(),
                          dir);
  ASSERT_EQ(r.status, 0) << r.err;
  std::ifstream in(js);
  const json j = json::parse(in);

  // The two samplings, rendered by `render --values` with the same view.
  int w = 0, h = 0, w2 = 0, h2 = 0;
  const RunResult rc = run(
      "render " + kVolume + " " + kView + " -o " + (dir / "c.png").string() + " --values " + (dir / "c.npy").string(),
      dir);
  ASSERT_EQ(rc.status, 0) << rc.err;
  const RunResult rt = run("render " + kVolume + " " + kView + " --sampling trilinear --oversample 2 -o " +
                               (dir / "t.png").string() + " --values " + (dir / "t.npy").string(),
                           dir);
  ASSERT_EQ(rt.status, 0) << rt.err;
  const std::vector<double> cell = read_npy(dir / "c.npy", w, h), tri = read_npy(dir / "t.npy", w2, h2);
  ASSERT_EQ(w, 48);
  ASSERT_EQ(h, 40);
  ASSERT_EQ(w2, w);
  ASSERT_EQ(h2, h);
  EXPECT_EQ(j["image"], json::array({48, 40}));

  // The window is render's default window of the cell image.
  double center = 0, width = 0;
  ASSERT_EQ(
      std::sscanf(rc.err.substr(rc.err.find("default window ")).c_str(), "default window %lf,%lf", &center, &width), 2)
      << rc.err;
  EXPECT_NEAR(j["window"]["center"].get<double>(), center, 1e-3 * width);
  EXPECT_NEAR(j["window"]["width"].get<double>(), width, 1e-3 * width);
  width = j["window"]["width"];

  // The phantom is HU with slope 1: physical differences are raw differences.
  const mipcast::Volume vol = mipcast::make_phantom(kDims);
  const double range = double(vol.max_raw) - double(vol.min_raw);
  EXPECT_EQ(j["psnr_range_raw"].get<double>(), range);
  const Metrics between = metrics(cell, tri, range, width);
  EXPECT_GT(between.max_abs, 0);  // the samplings differ at this view
  expect_metrics(j["difference"], between, "cell vs trilinear x2");
  EXPECT_LE(between.over5, between.over1);

  // Each against the truth, rendered here by the library.
  mipcast::ViewParams p;
  p.azimuth = 25;
  p.elevation = 10;
  p.width = 48;
  p.height = 40;
  p.zoom_fit = true;
  p.sampling = mipcast::Sampling::Trilinear;
  p.oversample = 8;
  const std::vector<double> raw_truth = mipcast::render_accurate(vol, mipcast::make_view(vol.dims, vol.spacing, p));
  std::vector<double> truth(raw_truth.size());
  for (size_t i = 0; i < truth.size(); ++i) truth[i] = raw_truth[i] - vol.bias();
  ASSERT_EQ(j["methods"].size(), 2u);
  EXPECT_EQ(j["methods"][0]["name"], "cell");
  EXPECT_EQ(j["methods"][1]["name"], "trilinear x2");
  EXPECT_EQ(j["methods"][1]["oversample"], 2);
  EXPECT_EQ(j["truth"]["oversample"], 8);
  expect_metrics(j["methods"][0]["vs_truth"], metrics(cell, truth, range, width), "cell vs truth");
  expect_metrics(j["methods"][1]["vs_truth"], metrics(tri, truth, range, width), "trilinear vs truth");

  // Render times: the median of 3 runs, within min..max.
  for (const json& m : j["methods"]) {
    const json& t = m["render"];
    std::vector<double> runs = t["runs_ms"];
    ASSERT_EQ(runs.size(), 3u);
    std::sort(runs.begin(), runs.end());
    EXPECT_EQ(t["median_ms"].get<double>(), runs[1]);
    EXPECT_EQ(t["min_ms"].get<double>(), runs[0]);
    EXPECT_EQ(t["max_ms"].get<double>(), runs[2]);
    EXPECT_GT(runs[0], 0);
  }
  EXPECT_NE(r.out.find("cell vs trilinear x2"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("wrote " + png.string()), std::string::npos) << r.out;

  // The picture: its size, both images in the window, the amplified difference, the crops.
  const Picture pic(png);
  ASSERT_TRUE(pic.data) << "cannot read " << png;
  EXPECT_EQ(j["picture"], json::array({pic.width, pic.height}));
  const int scale = int(j["panels"]["scale"].get<double>());
  ASSERT_EQ(double(scale), j["panels"]["scale"].get<double>());
  EXPECT_GE(pic.width, 3 * 48 * scale);
  EXPECT_GE(pic.height, 2 * 40 * scale);
  auto shown = [&](const std::vector<double>& v) {
    mipcast::Image img = mipcast::blank_image(vol, w, h);
    for (size_t i = 0; i < v.size(); ++i) img.raw[i] = uint16_t(v[i] + vol.bias());
    return mipcast::window_image(img, mipcast::Window{j["window"]["center"], width});
  };
  const json& crop = j["crop"];
  expect_panel(pic, j["panels"]["cell"], shown(cell), w, 0, 0, scale, &crop, "cell panel");
  expect_panel(pic, j["panels"]["other"], shown(tri), w, 0, 0, scale, &crop, "trilinear panel");
  const double white = j["difference_image"]["white"];
  EXPECT_NEAR(white, width / j["difference_image"]["amplification"].get<double>(), 1e-9);
  std::vector<uint8_t> diff(cell.size());
  for (size_t i = 0; i < diff.size(); ++i)
    diff[i] = uint8_t(std::lround(std::clamp(std::abs(cell[i] - tri[i]) / white, 0.0, 1.0) * 255));
  expect_panel(pic, j["panels"]["difference"], diff, w, 0, 0, scale, &crop, "difference panel");
  const int zoom = crop["zoom"];
  ASSERT_GE(zoom, 2);
  ASSERT_LE(crop["x"].get<int>() + crop["size"].get<int>(), w);
  ASSERT_LE(crop["y"].get<int>() + crop["size"].get<int>(), h);
  expect_panel(pic, j["panels"]["cell_crop"], shown(cell), w, crop["x"], crop["y"], zoom, nullptr, "cell crop");
  expect_panel(pic, j["panels"]["other_crop"], shown(tri), w, crop["x"], crop["y"], zoom, nullptr, "trilinear crop");
}

TEST_F(Compare, CropIsWhereTheShownImagesDifferMost) {
  const fs::path js = dir / "r.json";
  const RunResult r = run("compare " + kVolume + " " + kView + " --window 100,200 --truth-oversample 2 -q -o " +
                              (dir / "r.png").string() + " --json " + js.string(),
                          dir);
  ASSERT_EQ(r.status, 0) << r.err;
  std::ifstream in(js);
  const json j = json::parse(in);
  const RunResult rc = run("render " + kVolume + " " + kView + " -q -o " + (dir / "c.png").string() + " --values " +
                               (dir / "c.npy").string(),
                           dir);
  const RunResult rt = run("render " + kVolume + " " + kView + " --sampling trilinear --oversample 4 -q -o " +
                               (dir / "t.png").string() + " --values " + (dir / "t.npy").string(),
                           dir);
  ASSERT_EQ(rc.status + rt.status, 0) << rc.err << rt.err;
  int w = 0, h = 0;
  const std::vector<double> cell = read_npy(dir / "c.npy", w, h), tri = read_npy(dir / "t.npy", w, h);
  // A narrow window: the raw differences are largest elsewhere (on the bright vessels).
  EXPECT_EQ(j["window"]["center"], 100);
  EXPECT_EQ(j["window"]["width"], 200);
  const double lo = 0, hi = 200;
  const int size = j["crop"]["size"];
  auto sum = [&](int x0, int y0) {
    double s = 0;
    for (int y = y0; y < y0 + size; ++y)
      for (int x = x0; x < x0 + size; ++x) {
        const size_t i = size_t(y) * size_t(w) + size_t(x);
        s += std::abs(std::clamp(cell[i], lo, hi) - std::clamp(tri[i], lo, hi));
      }
    return s;
  };
  double best = 0;
  for (int y = 0; y + size <= h; ++y)
    for (int x = 0; x + size <= w; ++x) best = std::max(best, sum(x, y));
  EXPECT_GT(best, 0);
  EXPECT_NEAR(sum(j["crop"]["x"], j["crop"]["y"]), best, 1e-6 * best);
}

TEST_F(Compare, BadInputWritesNothing) {
  const std::string out = " -o " + (dir / "r.png").string() + " --json " + (dir / "r.json").string();
  const std::string base = "compare phantom:16 --truth-oversample 2";
  expect_failure(base + " --against cubic:4" + out, "--against: expected trilinear:N");
  expect_failure(base + " --against trilinear" + out, "--against");
  expect_failure(base + " --against trilinear:0" + out, "--against");
  expect_failure(base + " --against trilinear:65" + out, "--against");
  expect_failure(base + " --against trilinear:x" + out, "--against");
  expect_failure(base + " --truth-oversample 0" + out, "--truth-oversample");
  expect_failure(base + " --truth-oversample 65" + out, "--truth-oversample");
  expect_failure(base + " -o " + (dir / "r.jpg").string() + " --json " + (dir / "r.json").string(), "r.jpg");
  expect_failure(base + " -o " + (dir / "r").string(), ".png");
  expect_failure("compare " + (dir / "missing.nii").string() + " --truth-oversample 2" + out, "missing.nii");
  expect_failure(base + " -o " + (dir / "r.png").string() + " --json " + (dir / "no" / "r.json").string(), "r.json");
  expect_failure(base + " -o " + (dir / "no" / "r.png").string(), "r.png");
  expect_failure(base + " --sampling trilinear" + out, "--sampling");
  expect_failure(base + " --zoom 0" + out, "--zoom");
  expect_failure(base + " --crop 0,15,0,15,0,99" + out, "--crop");
  expect_failure(base + " --preset nope" + out, "--preset");
}
