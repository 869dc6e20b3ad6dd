#include "modes.hpp"

#include <cmath>
#include <sstream>

#include "mipcast/error.hpp"
#include "open.hpp"

namespace mipcast::cli {

std::string ModeParams::label() const {
  std::ostringstream o;
  o << mode;
  if (mode == "vrt") o << ", " << vrt.tf.name;
  if (mode == "mida") o << ", " << (mida_grey ? "grey" : mida.tf.name) << ", gamma " << mida.gamma;
  if (mode == "dmip") o << ", depth cue " << dmip.strength;
  if (mode == "lmip") o << ", threshold " << lmip.threshold;
  return o.str();
}

ModeParams mode_params(const RenderOptions& r, const VolumeInfo& info) {
  ModeParams p;
  p.mode = r.mode;
  if (r.mode == "vrt") {
    p.vrt = vrt_params(r, info, p.warning);
  } else if (r.mode == "mida") {
    if (!r.tf.empty()) {
      RenderOptions v = r;
      v.shading = "off";
      p.mida.tf = vrt_params(v, info, p.warning).tf;
    } else {
      p.mida_grey = true;
      p.mida.tf = grey_transfer_function(0, 1);  // replaced by the window's
    }
    p.mida.gamma = r.mida_gamma;
    p.mida.background = background_of(r);
    check_mida_params(p.mida);
  } else if (r.mode == "dmip") {
    p.dmip.strength = r.depth_cue;
    check_dmip_params(p.dmip);
  } else if (r.mode == "lmip") {
    p.lmip.threshold = lmip_threshold(r, info);
    check_lmip_params(p.lmip);
  } else {
    throw Error("mode", "'" + r.mode + "' is a projection");
  }
  return p;
}

ModeFrame render_mode(const Renderer& e, const View& v, ModeParams& p, const RenderOptions& r, const RenderControl& c,
                      DepthImage* depth) {
  ModeFrame f;
  if (p.mode == "dmip" || p.mode == "lmip") {
    RenderResult res = p.mode == "dmip" ? e.render_dmip(v, p.dmip, c, depth) : e.render_lmip(v, p.lmip, c, depth);
    f.image = std::move(res.image);
    f.stats = res.stats;
    return f;
  }
  ColorResult res;
  if (p.mode == "vrt") {
    res = e.render_vrt(v, p.vrt, c);
  } else {
    if (p.mida_grey) {
      const Window w = display_window(r, e.render(v, c).image, e.info());
      p.mida.tf = grey_transfer_function(w.lo(), w.hi());
      p.mida_grey = false;
    }
    res = e.render_mida(v, p.mida, c, depth);
  }
  f.image.width = res.image.width;
  f.image.height = res.image.height;
  f.rgb = res.image.rgb8(p.background());
  f.rgba = std::move(res.image);
  f.stats = res.stats;
  return f;
}

}  // namespace mipcast::cli
