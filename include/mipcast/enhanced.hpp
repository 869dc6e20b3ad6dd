#pragma once
// Depth-enhanced projections (docs/geometry.md, "Depth-enhanced projections"): depth-shaded MIP (DMIP), local MIP
// (LMIP, closest-vessel projection) and maximum intensity difference accumulation (MIDA). Each is defined on the
// samples of a MIP view, walked front to back.
#include <array>
#include <cstdint>

#include "mipcast/depth.hpp"
#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/image.hpp"
#include "mipcast/volume.hpp"
#include "mipcast/vrt.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// Depth-shaded MIP: each sample's raw value v becomes base + round((v - base) * w(d)), base the volume's smallest
/// raw value and d the sample's viewer_distance, with w(d) = 1 - strength * clamp(d / D, 0, 1), D the diameter of the
/// volume's bounding sphere; the pixel is the largest weighted value.
struct DmipParams {
  double strength = 0.5;  // 0..1: 0 is the MIP
};
/// Local MIP: front to back, the first sample whose value is at least `threshold` (physical units, HU for CT)
/// starts a climb that ends before the first sample lower than the one before it; the pixel is the climb's last
/// value, or the ray's maximum when no sample reaches the threshold.
struct LmipParams {
  double threshold = 0;
};
/// Maximum intensity difference accumulation (Bruckner and Groeller 2009): volume rendering without shading in which a
/// sample that raises the ray's running maximum of normalised values by delta scales the colour and opacity
/// accumulated before it by 1 - delta. Values are normalised over the transfer function's opacity points (first to
/// last); gamma in [-1, 0) scales delta by 1 + gamma (-1: volume rendering), gamma in (0, 1] blends the gamma-0
/// image towards the MIP's (the transfer function's colour and opacity at the ray's maximum).
struct MidaParams {
  TransferFunction tf;
  double gamma = 0;
  std::array<float, 3> background{0, 0, 0};  // composited behind the rays, in [0, 1]
};

/// The weight of a sample at distance `mm` from the viewer (DmipParams), in double precision.
double depth_cue_weight(const ViewSetup& view, double mm, double strength);
/// A grey transfer function for MIDA from a display window: opacity from 0 at lo to 1 at hi, white.
TransferFunction grey_transfer_function(double lo, double hi);

/// Throw Error naming the parameter ("depth cue", "threshold", "mida gamma", "transfer function", "background").
void check_dmip_params(const DmipParams& p);
void check_lmip_params(const LmipParams& p);
void check_mida_params(const MidaParams& p);

/// The definitions transcribed, each ray's samples in order (the view's mode must be MIP: Error naming "mode").
/// `depth`, when given, gets the distance from the viewer of the sample that gave each pixel (the first, front to
/// back, with the pixel's weighted value for DMIP; the sample where the climb reached its value for LMIP, or the
/// MIP's when no sample reaches the threshold).
Image render_dmip_reference(const Volume& vol, const ViewSetup& view, const DmipParams& p, DepthImage* depth = nullptr);
Image render_lmip_reference(const Volume& vol, const ViewSetup& view, const LmipParams& p, DepthImage* depth = nullptr);
/// MIDA's `depth`: the first sample, front to back, at which the accumulated opacity reaches 1/2 (NaN where it
/// does not), the surface a click on a volume rendering points at.
ColorImage render_mida_reference(const Volume& vol, const ViewSetup& view, const MidaParams& p,
                                 DepthImage* depth = nullptr);

MIPCAST_API_END
}  // namespace mipcast
