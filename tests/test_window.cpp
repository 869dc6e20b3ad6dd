// Display windows: the preset table and the default window on synthetic projection images.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <string>

#include "mipcast/error.hpp"
#include "mipcast/window.hpp"

using namespace mipcast;

namespace {

/// A width x height image whose pixel i has physical value f(i) (raw values through the type's bias and the
/// map's inverse, rounded).
Image make_image(ValueType type, ValueMap map, int width, int height, const std::function<double(int)>& f) {
  Image img;
  img.width = width;
  img.height = height;
  img.type = type;
  img.map = map;
  img.raw.resize(size_t(width) * size_t(height));
  for (int i = 0; i < width * height; ++i) {
    const double value = std::round((f(i) - map.intercept) / map.slope);
    img.raw[size_t(i)] = uint16_t(int32_t(value) + img.bias());
  }
  return img;
}

RawRange range_of(const Image& img) {
  const auto [lo, hi] = std::minmax_element(img.raw.begin(), img.raw.end());
  return {*lo, *hi};
}

void expect_within(const Window& w, double lo, double hi, const std::string& what) {
  EXPECT_GT(w.width, 0) << what;
  EXPECT_GE(w.lo(), lo) << what << ": window " << w.lo() << " .. " << w.hi();
  EXPECT_LE(w.hi(), hi) << what << ": window " << w.lo() << " .. " << w.hi();
}

}  // namespace

TEST(WindowPresets, Table) {
  struct Expected {
    const char* name;
    double center, width;
  };
  const Expected expected[] = {{"angio", 300, 600},  {"bone", 400, 1800},   {"brain", 40, 80},
                               {"lung", -600, 1500}, {"mip-ct", 300, 1600}, {"soft", 40, 400}};
  ASSERT_EQ(window_presets().size(), std::size(expected));
  for (size_t i = 0; i < std::size(expected); ++i) {
    EXPECT_STREQ(window_presets()[i].name, expected[i].name);
    const Window w = window_preset(expected[i].name);
    EXPECT_EQ(w.center, expected[i].center) << expected[i].name;
    EXPECT_EQ(w.width, expected[i].width) << expected[i].name;
    EXPECT_GT(std::strlen(window_presets()[i].use), 0u);
  }
  EXPECT_EQ(window_preset_names(), "angio, bone, brain, lung, mip-ct, soft");
  EXPECT_EQ(window_preset("lung").lo(), -1350);
  EXPECT_EQ(window_preset("lung").hi(), 150);
}

TEST(WindowPresets, UnknownNameIsOneLineWithoutOptionNames) {
  try {
    window_preset("Bone");
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_EQ(m, "window preset: unknown 'Bone' (angio, bone, brain, lung, mip-ct, soft)");
  }
  EXPECT_THROW(window_preset(""), Error);
}

TEST(WindowPresets, HuLikeValues) {
  EXPECT_TRUE(looks_like_hu(-2048));
  EXPECT_TRUE(looks_like_hu(-1024));
  EXPECT_TRUE(looks_like_hu(-1000));
  EXPECT_FALSE(looks_like_hu(0));     // MR, or a CT stored without its intercept
  EXPECT_FALSE(looks_like_hu(-100));  // no air
}

// 40% padding at -2048 (the volume's minimum, also the value of no-sample pixels), the rest 0..400.
TEST(DefaultWindow, IgnoresPadding) {
  const Image img = make_image(ValueType::I16, {}, 100, 80, [](int i) { return i % 10 < 4 ? -2048 : i % 401; });
  for (Mode m : {Mode::Mip, Mode::MinIp, Mode::Aip}) {
    expect_within(default_window(img, m, range_of(img)), -10, 410, mode_name(m));
    expect_within(default_window(img, m), -10, 410, std::string(mode_name(m)) + " without the volume's range");
    EXPECT_GT(default_window(img, m).width, 300) << mode_name(m);
  }
}

// Padding at -3024 that is not the volume's minimum of record, and pixels where padding was blended with air
// (-3000 .. -1100): all below -1024 HU, so left out of an HU-like image.
TEST(DefaultWindow, IgnoresPaddingBlendsBelowAir) {
  const Image img = make_image(ValueType::I16, {}, 120, 100, [](int i) {
    if (i % 10 < 3) return -3024.0;
    if (i % 10 == 3) return -3000.0 + (i % 1900);
    return -1000.0 + (i % 1401);  // air .. 400 HU
  });
  const Window w = default_window(img, Mode::Mip, RawRange{0, 65535});
  expect_within(w, -1010, 410, "mip");
  EXPECT_GT(w.width, 1000);
}

// A contrast bolus at the scanner's ceiling (3071 HU) in 3% of the pixels is clipped by the fence: the window
// ends well below it and the 0..1000 HU anatomy keeps most of the grey levels.
TEST(DefaultWindow, ClipsTheBrightTailOfAMip) {
  const Image img = make_image(ValueType::I16, {}, 100, 100, [](int i) { return i % 100 < 3 ? 3071 : i % 1001; });
  const Window w = default_window(img, Mode::Mip, range_of(img));
  EXPECT_LT(w.hi(), 2000);
  EXPECT_GE(w.hi(), 950);  // at least the 95th percentile
  EXPECT_LE(w.lo(), 60);
}

TEST(DefaultWindow, ConstantImageGivesValidWindow) {
  for (ValueType t : {ValueType::U16, ValueType::I16}) {
    const Image img = make_image(t, {}, 16, 9, [](int) { return 70; });
    for (Mode m : {Mode::Mip, Mode::MinIp, Mode::Aip}) {
      const Window w = default_window(img, m, range_of(img));
      EXPECT_GT(w.width, 0);
      EXPECT_EQ(w.center, 70) << type_name(t) << " " << mode_name(m);
      const Window w2 = default_window(img, m);
      EXPECT_GT(w2.width, 0);
    }
  }
  // Every pixel without a sample (the volume's minimum).
  const Image empty = make_image(ValueType::I16, {}, 8, 8, [](int) { return -2048; });
  const Window w = default_window(empty, Mode::Mip, RawRange{empty.raw[0], uint16_t(empty.raw[0] + 1000)});
  EXPECT_GT(w.width, 0);
  EXPECT_EQ(w.center, -2048);
  // Two values, one dominant: the full range of the candidates.
  const Image two = make_image(ValueType::U16, {}, 10, 10, [](int i) { return i == 0 ? 300 : 100; });
  const Window t = default_window(two, Mode::Mip, RawRange{0, 300});
  EXPECT_EQ(t.lo(), 100);
  EXPECT_EQ(t.hi(), 300);
}

// An MR MIP (uint16): half the pixels without a sample at 0, the rest 100..1000.
TEST(DefaultWindow, UnsignedImageIgnoresNoSamplePixels) {
  const Image img = make_image(ValueType::U16, {}, 64, 64, [](int i) { return i % 2 ? 0 : 100 + i % 901; });
  const Window w = default_window(img, Mode::Mip, RawRange{0, 1000});
  expect_within(w, 90, 1010, "u16");
  EXPECT_GT(w.width, 700);
}

// Floats mapped linearly to 16 bits (a non-exact ValueMap): the window is in physical units.
TEST(DefaultWindow, MappedValues) {
  ValueMap map;
  map.slope = 0.0173344;
  map.intercept = 12.99;
  map.exact = false;
  const Image img =
      make_image(ValueType::U16, map, 100, 50, [](int i) { return i % 5 == 0 ? 12.99 : 100 + (i % 1000) * 0.9; });
  const Window w = default_window(img, Mode::Mip, RawRange{0, 65535});
  expect_within(w, 99, 1001, "mapped");
  EXPECT_GT(w.width, 700);
  // A mapped CT (floats in HU): padding below -1024 HU is left out even when it is not the minimum.
  ValueMap ct;
  ct.slope = 0.08;
  ct.intercept = -3024;
  ct.exact = false;
  const Image img2 = make_image(ValueType::U16, ct, 100, 50, [](int i) {
    if (i % 5 == 0) return -3024.0;
    if (i % 5 == 1) return -2000.0;
    return double(i % 401);
  });
  expect_within(default_window(img2, Mode::Aip), -1, 401, "mapped CT");
  // A negative slope reverses raw order; the window is still lo < hi.
  ValueMap neg;
  neg.slope = -1;
  neg.intercept = 1000;
  neg.exact = false;
  const Image img3 = make_image(ValueType::U16, neg, 40, 40, [](int i) { return 100 + i % 801; });
  expect_within(default_window(img3, Mode::Mip), 99, 901, "negative slope");
}

// A MinIP may mark its no-sample pixels with the volume's maximum: left out too.
TEST(DefaultWindow, MinIpIgnoresTheVolumeMaximum) {
  const Image img = make_image(ValueType::U16, {}, 50, 50, [](int i) { return i % 3 == 0 ? 4000 : 100 + i % 201; });
  expect_within(default_window(img, Mode::MinIp, RawRange{0, 4000}), 99, 301, "minip");
}

TEST(WindowImage, MapsTheWindowToGreyLevels) {
  const Image img = make_image(ValueType::I16, {}, 5, 1, [](int i) { return -100 + 50 * i; });  // -100..100
  const std::vector<uint8_t> g = window_image(img, Window{0, 100});
  EXPECT_EQ(g, (std::vector<uint8_t>{0, 0, 128, 255, 255}));
  EXPECT_EQ(window_image(img, 0, 100), g);
  double c = 0, w = 0;
  default_window(img, c, w);
  EXPECT_EQ(c, default_window(img).center);
  EXPECT_EQ(w, default_window(img).width);
}
