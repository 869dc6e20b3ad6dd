// The depth-enhanced projections (docs/geometry.md, "Depth-enhanced projections"): their parameters and the
// reference, each ray's samples in order into the operators of enhanced.hpp.
#include "src/render/enhanced.hpp"

#include <cmath>
#include <limits>
#include <string>

#include "mipcast/error.hpp"
#include "mipcast/image.hpp"

namespace mipcast {

double depth_cue_weight(const ViewSetup& view, double mm, double strength) {
  return cue_weight(mm, 2.0 * ViewerDistance(view).radius(), strength);
}

TransferFunction grey_transfer_function(double lo, double hi) {
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(hi > lo)) throw Error("window", "needs a width > 0");
  TransferFunction tf;
  tf.name = "window";
  tf.opacity = {{lo, 0.0}, {hi, 1.0}};
  tf.color = {{lo, {1, 1, 1}}};
  return tf;
}

void check_dmip_params(const DmipParams& p) {
  if (!(p.strength >= 0 && p.strength <= 1)) throw Error("depth cue", "must be in 0..1");
}

void check_lmip_params(const LmipParams& p) {
  if (!std::isfinite(p.threshold)) throw Error("threshold", "must be a finite number");
}

void check_mida_params(const MidaParams& p) {
  if (!(p.gamma >= -1 && p.gamma <= 1)) throw Error("mida gamma", "must be in -1..1");
  VrtParams v;
  v.tf = p.tf;
  v.shading.on = false;
  v.background = p.background;
  check_vrt_params(v);
  if (!p.tf.gradient_opacity.empty())
    throw Error("transfer function", "MIDA takes no gradient opacity (it shades nothing)");
}

void check_mip_view(const ViewSetup& view, const char* what) {
  if (view.mode != Mode::Mip)
    throw Error("mode", std::string(what) + " takes the samples of a MIP view, not " + mode_name(view.mode));
}

MidaContext make_mida_context(const MidaParams& p, const VolumeInfo& info) {
  check_mida_params(p);
  MidaContext x;
  VrtParams v;
  v.tf = p.tf;
  v.shading.on = false;
  x.t = make_vrt_table(v, info);
  x.gamma = float(p.gamma);
  x.k = float(1.0 + std::min(p.gamma, 0.0));
  const double lo = p.tf.opacity.front().value, hi = p.tf.opacity.back().value;
  x.norm.resize(size_t(x.t.hi - x.t.lo) + 1);
  for (size_t i = 0; i < x.norm.size(); ++i) {
    const double phys = info.map.physical(int32_t(x.t.lo + i) - info.bias());
    x.norm[i] = hi > lo ? float(std::clamp((phys - lo) / (hi - lo), 0.0, 1.0)) : phys >= lo ? 1.0f : 0.0f;
  }
  return x;
}

namespace {

void start_depth(const ViewSetup& view, DepthImage* depth) {
  if (!depth) return;
  depth->width = view.width;
  depth->height = view.height;
  depth->mm.assign(size_t(view.width) * size_t(view.height), std::numeric_limits<float>::quiet_NaN());
}

}  // namespace

int32_t lmip_raw_threshold(const LmipParams& p, const VolumeInfo& info) {
  check_lmip_params(p);
  const ValueMap& m = info.map;
  if (!(m.slope > 0)) throw Error("threshold", "needs values that grow with the stored ones");
  // The smallest raw value whose physical value is at least the threshold.
  const double guess = std::ceil((p.threshold - m.intercept) / m.slope) + info.bias();
  int64_t r = int64_t(std::clamp(guess, -1.0, 65537.0));
  auto above = [&](int64_t raw) { return m.physical(int32_t(raw - info.bias())) >= p.threshold; };
  while (r > 0 && r <= 65536 && above(r - 1)) --r;
  while (r < 0 || (r <= 65535 && !above(r))) ++r;
  return int32_t(std::min<int64_t>(r, 65536));
}

Image render_dmip_reference(const Volume& vol, const ViewSetup& view, const DmipParams& p, DepthImage* depth) {
  if (view.dims != vol.dims) throw Error("view", "made for another volume");
  check_mip_view(view, "dmip");
  check_dmip_params(p);
  DmipContext x(view);
  x.strength = p.strength;
  x.base = volume_info(vol).min_raw;
  Image img = blank_image(vol, view.width, view.height);
  start_depth(view, depth);
  for (int r = 0; r < view.height; ++r)
    for (int c = 0; c < view.width; ++c) {
      DmipRay ray;
      ray.ctx = &x;
      walk_ray(vol, view, c, r, ray);
      if (!ray.any) continue;
      const size_t i = size_t(r) * size_t(view.width) + size_t(c);
      img.raw[i] = ray.best;
      if (depth) depth->mm[i] = float(ray.depth);
    }
  return img;
}

Image render_lmip_reference(const Volume& vol, const ViewSetup& view, const LmipParams& p, DepthImage* depth) {
  if (view.dims != vol.dims) throw Error("view", "made for another volume");
  check_mip_view(view, "lmip");
  LmipContext x;
  x.threshold = lmip_raw_threshold(p, volume_info(vol));
  Image img = blank_image(vol, view.width, view.height);
  start_depth(view, depth);
  const ViewerDistance distance(view);
  for (int r = 0; r < view.height; ++r)
    for (int c = 0; c < view.width; ++c) {
      LmipRay ray;
      ray.ctx = &x;
      walk_ray(vol, view, c, r, ray);
      if (!ray.any) continue;
      const size_t i = size_t(r) * size_t(view.width) + size_t(c);
      img.raw[i] = ray.best;
      if (depth) depth->mm[i] = float(ray.at.distance(distance));
    }
  return img;
}

ColorImage render_mida_reference(const Volume& vol, const ViewSetup& view, const MidaParams& p, DepthImage* depth) {
  if (view.dims != vol.dims) throw Error("view", "made for another volume");
  check_mip_view(view, "mida");
  const MidaContext x = make_mida_context(p, volume_info(vol));
  ColorImage img;
  img.width = view.width;
  img.height = view.height;
  img.rgba.assign(size_t(view.width) * size_t(view.height) * 4, 0.0f);
  const bool tri = view.sampling == Sampling::Trilinear;
  const uint16_t none = volume_info(vol).min_raw;  // the MIP pixel of a ray without samples
  start_depth(view, depth);
  const ViewerDistance distance(view);
  for (int r = 0; r < view.height; ++r)
    for (int c = 0; c < view.width; ++c) {
      MaxRay mip;
      walk_ray(vol, view, c, r, mip);
      MidaRay ray;
      ray.ctx = &x;
      ray.set_top(mip.any ? mip.top : none);
      ray.vr = vrt_ray(view, x.t, c, r, tri ? 0 : view.ray(c, r).m);
      walk_ray(vol, view, c, r, ray);
      ray.result(&img.rgba[(size_t(r) * size_t(view.width) + size_t(c)) * 4]);
      if (depth && ray.half) depth->mm[size_t(r) * size_t(view.width) + size_t(c)] = float(ray.at.distance(distance));
    }
  return img;
}

}  // namespace mipcast
