#pragma once
// Display windows: which physical values (e.g. HU) an 8-bit display image spans. Named presets for CT, and
// a default window chosen from the rendered image's own values (docs/display.md has the exact rule).
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/image.hpp"
#include "mipcast/projection.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// Physical values [center - width/2, center + width/2] are shown from black to white; width > 0.
struct Window {
  double center = 0;
  double width = 1;
  double lo() const { return center - width / 2; }
  double hi() const { return center + width / 2; }
};

/// A named CT window, in Hounsfield units.
struct WindowPreset {
  const char* name;
  double center;
  double width;
  const char* use;  // what it shows, for help texts
};

/// The presets, in alphabetical order: angio, bone, brain, lung, mip-ct, soft.
std::span<const WindowPreset> window_presets();
/// "angio, bone, brain, lung, mip-ct, soft".
std::string window_preset_names();
/// The preset's window; throws Error naming "window preset" when it is unknown.
Window window_preset(const std::string& name);

/// True when the smallest physical value of a volume (or image) looks like a CT's in HU: air or padding at
/// -900 or below. MR, and CT stored without its rescale intercept, are not HU-like.
bool looks_like_hu(double min_physical);

/// The raw range of the rendered volume (Volume::min_raw, max_raw).
struct RawRange {
  uint16_t min = 0;
  uint16_t max = 0;
};

/// The default window of a projection image: robust percentiles of its pixels inside the scanned region
/// (no-sample and padding pixels excluded), chosen per projection mode. `volume` (the rendered volume's
/// raw range) lets it recognise the no-sample pixels; without it the image's own minimum stands for them.
/// Always returns width > 0. The rule: docs/display.md.
Window default_window(const Image& img, Mode mode = Mode::Mip, std::optional<RawRange> volume = std::nullopt);
/// The same for a MIP, as center and width.
void default_window(const Image& img, double& center, double& width);

/// 8-bit display image: the window's physical values to 0..255 (clamped, rounded to nearest).
std::vector<uint8_t> window_image(const Image& img, const Window& w);
std::vector<uint8_t> window_image(const Image& img, double center, double width);

MIPCAST_API_END
}  // namespace mipcast
