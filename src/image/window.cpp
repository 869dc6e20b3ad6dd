// Display windows: CT presets and the default window of a projection image (docs/display.md).
#include "mipcast/window.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "mipcast/error.hpp"

namespace mipcast {

namespace {

// Centre / width in HU. Standard clinical values, except mip-ct: a MIP of a contrast CT shows the largest
// value along each ray, so soft tissue rarely appears and the body is bone, contrast and enhanced organs.
constexpr std::array<WindowPreset, 6> kPresets{{
    {"angio", 300, 600, "contrasted vessels (CT angiography), 0..600 HU"},
    {"bone", 400, 1800, "bone, -500..1300 HU"},
    {"brain", 40, 80, "brain parenchyma, 0..80 HU"},
    {"lung", -600, 1500, "lung parenchyma and airways, -1350..150 HU"},
    {"mip-ct", 300, 1600, "a MIP of a contrast CT: vessels, bone and organs, -500..1100 HU"},
    {"soft", 40, 400, "soft tissue and mediastinum, -160..240 HU"},
}};

// The default window (docs/display.md): Tukey's fences Q1 - 1.5 IQR and Q3 + 1.5 IQR of the candidate
// pixels, each kept between two percentiles. A MIP's anatomy is its bright few percent (contrast, bone), and a
// contrast bolus or metal at the scanner's ceiling is a long tail above it: the fence clips that tail, the
// percentiles keep at least the top 0.5% and at most the top 5% white (and the same at the bottom for a MinIP).
constexpr double kFence = 1.5;
constexpr double kOuterLo = 0.5, kInnerLo = 5, kInnerHi = 95, kOuterHi = 99.5;

constexpr double kHuAirOrBelow = -900;  // looks_like_hu: a smallest value at or below this
constexpr double kHuFloor = -1024.5;    // HU-like pixels below this are padding (or padding blended with air)

// The raw value at nearest rank ceil(q/100 n) of the histogram's n counts (n > 0).
uint16_t percentile(const std::vector<uint32_t>& hist, uint64_t n, double q) {
  const uint64_t rank = std::max<uint64_t>(1, uint64_t(std::ceil(q / 100 * double(n))));
  uint64_t seen = 0;
  for (size_t v = 0; v < hist.size(); ++v) {
    seen += hist[v];
    if (seen >= rank) return uint16_t(v);
  }
  return uint16_t(hist.size() - 1);
}

}  // namespace

std::span<const WindowPreset> window_presets() { return kPresets; }

std::string window_preset_names() {
  std::string s;
  for (const auto& p : kPresets) {
    if (!s.empty()) s += ", ";
    s += p.name;
  }
  return s;
}

Window window_preset(const std::string& name) {
  for (const auto& p : kPresets)
    if (name == p.name) return {p.center, p.width};
  throw Error("window preset", "unknown '" + name + "' (" + window_preset_names() + ")");
}

bool looks_like_hu(double min_physical) { return min_physical <= kHuAirOrBelow; }

Window default_window(const Image& img, Mode mode, std::optional<RawRange> volume) {
  if (img.raw.empty()) return {};
  const auto phys = [&](uint32_t raw) { return img.map.physical(int32_t(raw) - img.bias()); };
  std::vector<uint32_t> hist(65536, 0);
  for (uint16_t v : img.raw) ++hist[v];
  uint32_t image_min = 0;
  while (hist[image_min] == 0) ++image_min;
  // Excluded: the no-sample value (the volume's minimum, which is also where padding usually sits), in a
  // MinIP also the volume's maximum, and for HU-like data everything below -1024 HU: padding, padding
  // blended with air, or in an AIP a ray averaged with padding (darker than the body; left out, the window
  // shows the lungs and mediastinum of a chest instead of the padding's gradient).
  const uint32_t no_sample = volume ? volume->min : image_min;
  const bool hu = looks_like_hu(std::min(phys(no_sample), phys(image_min)));
  std::vector<uint32_t> kept = hist;
  for (uint32_t v = 0; v < kept.size(); ++v)
    if (v == no_sample || (mode == Mode::MinIp && volume && v == volume->max) || (hu && phys(v) < kHuFloor))
      kept[v] = 0;
  uint64_t n = 0;
  for (uint32_t c : kept) n += c;
  if (n == 0) {  // nothing but no-sample or padding pixels: fall back to all of them
    kept = hist;
    n = img.raw.size();
  }
  // In raw units (the map is linear, so fences and percentiles carry over to physical values).
  const auto q = [&](double pct) { return double(percentile(kept, n, pct)); };
  const double q1 = q(25), q3 = q(75), iqr = q3 - q1;
  double a = std::clamp(q1 - kFence * iqr, q(kOuterLo), q(kInnerLo));
  double b = std::clamp(q3 + kFence * iqr, q(kInnerHi), q(kOuterHi));
  if (!(b > a)) {  // one dominant value: the candidates' full range instead
    a = q(0);
    b = q(100);
  }
  const auto physical = [&](double raw) { return (raw - img.bias()) * img.map.slope + img.map.intercept; };
  a = physical(a);
  b = physical(b);
  if (a > b) std::swap(a, b);  // a negative slope
  if (!(b > a)) {              // a constant image: one raw step wide, centred on its value
    const double step = std::max(std::abs(img.map.slope), 1e-9);
    return {a, step};
  }
  return {(a + b) / 2, b - a};
}

void default_window(const Image& img, double& center, double& width) {
  const Window w = default_window(img);
  center = w.center;
  width = w.width;
}

std::vector<uint8_t> window_image(const Image& img, const Window& w) {
  std::vector<uint8_t> out(img.raw.size());
  if (img.raw.empty()) return out;
  const double lo = w.lo();
  const auto gray = [&](uint16_t raw) {
    const double v = img.map.physical(int32_t(raw) - img.bias());
    const double t = (v - lo) / w.width * 255.0;
    return uint8_t(std::clamp(std::lround(t), 0L, 255L));
  };
  // One evaluation per raw value present (a table over the image's range), then a lookup per pixel.
  const auto [mn, mx] = std::minmax_element(img.raw.begin(), img.raw.end());
  std::vector<uint8_t> table(size_t(*mx - *mn) + 1);
  if (table.size() >= img.raw.size()) {
    for (size_t i = 0; i < img.raw.size(); ++i) out[i] = gray(img.raw[i]);
    return out;
  }
  for (size_t v = 0; v < table.size(); ++v) table[v] = gray(uint16_t(*mn + v));
  for (size_t i = 0; i < img.raw.size(); ++i) out[i] = table[img.raw[i] - *mn];
  return out;
}

std::vector<uint8_t> window_image(const Image& img, double center, double width) {
  return window_image(img, Window{center, width});
}

}  // namespace mipcast
