#pragma once
// Volume rendering (VRT, docs/geometry.md "Volume rendering"): front-to-back emission-absorption compositing of the
// samples a view defines, through a transfer function of physical values, with Blinn-Phong shading by a headlight.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// A point of a piecewise-linear curve: at `value`, `y` (constant beyond the first and last points).
struct CurvePoint {
  double value = 0;
  double y = 0;
};
/// A colour stop: at `value`, red, green and blue in [0, 1].
struct ColorPoint {
  double value = 0;
  std::array<double, 3> rgb{1, 1, 1};
};

/// Opacity and colour over physical values (HU for CT), optionally opacity over the gradient magnitude.
struct TransferFunction {
  std::string name;
  std::string units;                         // "HU" for CT presets, "" when the values suit any volume
  std::vector<CurvePoint> opacity;           // opacity per reference step (docs/geometry.md), in [0, 1]
  std::vector<ColorPoint> color;             // at least one stop
  std::vector<CurvePoint> gradient_opacity;  // factor in [0, 1] over |gradient| (units per mm); empty: 1
};

/// The built-in presets: "ct-bone", "ct-angio", "ct-soft", "ct-lung", "ct-cardiac", "mr-angio", "mr-default".
std::vector<std::string> transfer_function_presets();
/// A preset by name; throws Error naming "transfer function" when there is none.
TransferFunction transfer_function_preset(const std::string& name);
/// Parses the JSON form (docs/vrt.md); throws Error naming `name` (a file name, for example) and the field.
TransferFunction parse_transfer_function(const std::string& json, const std::string& name);
/// A preset name, or a JSON file; throws Error naming the file.
TransferFunction load_transfer_function(const std::string& preset_or_path);
/// The JSON form, which parse_transfer_function reads back.
std::string transfer_function_json(const TransferFunction& tf);
/// Every point value v moved to c + (v - c) * scale + shift, where c is the midpoint of the opacity curve's first and
/// last values: the counterpart of a window's centre (shift) and width (scale). Throws Error naming "tf scale" unless
/// scale > 0 and finite, "tf shift" unless finite.
TransferFunction moved(const TransferFunction& tf, double shift, double scale);
/// A warning when `tf` is for HU and the volume's values do not look like HU (empty otherwise).
std::string transfer_function_warning(const TransferFunction& tf, const VolumeInfo& info);

/// Blinn-Phong with a headlight (light and eye along the ray): colour * (ambient + diffuse |N.L|) + specular
/// |N.L|^power.
struct Shading {
  bool on = true;
  float ambient = 0.1f, diffuse = 0.9f, specular = 0.2f, power = 10.0f;
};

/// Accumulated opacity at which a ray ends (part of the definition: the reference ends there too).
inline constexpr float kTerminationOpacity = 255.0f / 256.0f;

struct VrtParams {
  TransferFunction tf;
  Shading shading;
  std::array<float, 3> background{0, 0, 0};  // composited behind the rays, in [0, 1]
};

/// A colour image: premultiplied red, green, blue and opacity per pixel (row-major, 4 floats per pixel), before the
/// background.
struct ColorImage {
  int width = 0, height = 0;
  std::vector<float> rgba;
  /// 8-bit RGB over `background`: round(255 * clamp(c + (1 - a) * background, 0, 1)) per channel.
  std::vector<uint8_t> rgb8(const std::array<float, 3>& background) const;
};

/// What Renderer::render_vrt gives.
struct ColorResult {
  ColorImage image;
  RenderStats stats;
};

/// Throws Error naming the parameter when `p` cannot be rendered (opacity outside [0, 1], unsorted points, shading
/// terms negative or not finite, background outside [0, 1]).
void check_vrt_params(const VrtParams& p);

/// The definition transcribed, sample after sample (docs/geometry.md); the fast engine (Renderer::render_vrt) gives
/// the same bits.
ColorImage render_vrt_reference(const Volume& vol, const ViewSetup& view, const VrtParams& p);

/// The volume renderings of the parts of one volume split along `axis` (each a part's renderer's for `view`, given
/// in increasing order of their planes), composited front to back along each pixel's ray ("over", premultiplied);
/// the parts behind a ray once its opacity reaches kTerminationOpacity add nothing. The whole's image up to rounding
/// and where each part's rays end (docs/distributed.md). Throws Error naming "parts" when the images differ in size
/// from the view or there are none.
ColorImage compose_vrt_parts(const ViewSetup& view, int axis, const std::vector<const ColorImage*>& parts);

/// The volume rendering truth for judging the samplings (mipcast compare --mode vrt): `view` samples trilinearly
/// (its oversampling the truth's); the values, the transfer function, the opacity correction, the gradients and the
/// shading in double precision, nothing rounded or tabulated. Premultiplied RGBA per pixel (4 values each).
std::vector<double> render_vrt_accurate(const Volume& vol, const ViewSetup& view, const VrtParams& p,
                                        const AccurateOptions& opt = {});

MIPCAST_API_END
}  // namespace mipcast
