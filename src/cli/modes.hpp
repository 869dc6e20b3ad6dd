#pragma once
// The modes beyond the projections (volume rendering, DMIP, LMIP, MIDA) as the commands and the server render them:
// their parameters from the options, and one frame of a view.
#include <array>
#include <optional>
#include <string>

#include "mipcast/enhanced.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "options.hpp"

namespace mipcast::cli {

/// The parameters of r's mode for a volume, checked (Error naming the parameter); `warning` gets the transfer
/// function's warning for the volume (empty when it suits).
struct ModeParams {
  std::string mode;
  VrtParams vrt;
  MidaParams mida;
  bool mida_grey = false;  // mida without a transfer function: grey from the window, set from the first frame's MIP
  DmipParams dmip;
  LmipParams lmip;
  std::string warning;
  bool colour() const { return mode == "vrt" || mode == "mida"; }
  std::array<float, 3> background() const { return mode == "mida" ? mida.background : vrt.background; }
  std::string label() const;  // "vrt, ct-bone", "lmip, threshold 150", ...
};
ModeParams mode_params(const RenderOptions& r, const VolumeInfo& info);

/// One frame: a grey image (dmip, lmip) or a colour one (vrt, mida; rgb over the background too).
struct ModeFrame {
  Image image;
  ColorImage rgba;
  std::vector<uint8_t> rgb;
  RenderStats stats;
};
/// Renders `v` in the mode of `p` (a MIDA without a transfer function takes its window from r, or from the view's MIP
/// the first time, and keeps it in p); `depth` for dmip, lmip and mida.
ModeFrame render_mode(const Renderer& e, const View& v, ModeParams& p, const RenderOptions& r,
                      const RenderControl& c = {}, DepthImage* depth = nullptr);

}  // namespace mipcast::cli
