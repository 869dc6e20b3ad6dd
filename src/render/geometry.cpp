#include "mipcast/geometry.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "mipcast/error.hpp"

namespace mipcast {

void sincos_deg(double deg, double& s, double& c) {
  double a = std::fmod(deg, 360.0);
  if (a < 0) a += 360.0;
  if (a == 0.0) {
    s = 0;
    c = 1;
    return;
  }
  if (a == 90.0) {
    s = 1;
    c = 0;
    return;
  }
  if (a == 180.0) {
    s = 0;
    c = -1;
    return;
  }
  if (a == 270.0) {
    s = -1;
    c = 0;
    return;
  }
  const double rad = a * (M_PI / 180.0);
  s = std::sin(rad);
  c = std::cos(rad);
}

Camera make_camera(double azimuth_deg, double elevation_deg) {
  double st, ct, se, ce;
  sincos_deg(azimuth_deg, st, ct);
  sincos_deg(elevation_deg, se, ce);
  Camera cam;
  cam.r = {ct, st, 0.0};
  cam.f = {-st * ce, ct * ce, -se};
  cam.u = {-st * se, ct * se, ce};
  return cam;
}

namespace {
int64_t to_fixed(double v) { return std::llround(std::ldexp(v, kFracBits)); }
}  // namespace

void check_view_params(const ViewParams& p) {
  if (!std::isfinite(p.azimuth) || !std::isfinite(p.elevation))
    throw Error("view: azimuth and elevation must be finite numbers");
  if (!(p.zoom > 0) || !std::isfinite(p.zoom) || p.zoom > 1e4 || p.zoom < 1e-4)
    throw Error("--zoom: must be in [1e-4, 1e4]");
  if (p.pixel_size < 0 || !std::isfinite(p.pixel_size)) throw Error("--pixel-size: must be > 0");
  if (p.width < 0 || p.height < 0 || p.width > 16384 || p.height > 16384)
    throw Error("--size: width and height must be in 1..16384");
}

ViewSetup make_view(const std::array<int64_t, 3>& dims, const std::array<double, 3>& sp, const ViewParams& p) {
  check_view_params(p);
  ViewSetup v;
  const int64_t largest = std::max({dims[0], dims[1], dims[2]});
  v.width = p.width ? p.width : int(largest);
  v.height = p.height ? p.height : int(largest);
  if (v.width > 16384 || v.height > 16384) throw Error("view: default image size exceeds 16384 pixels");

  Vec3 C;
  for (int a = 0; a < 3; ++a) C[a] = (dims[a] - 1) * sp[a] / 2.0;
  const double diag = 2.0 * std::sqrt(C[0] * C[0] + C[1] * C[1] + C[2] * C[2]);
  v.pixel = p.pixel_size > 0 ? p.pixel_size : diag / (p.zoom * std::max(v.width, v.height));
  v.cam = make_camera(p.azimuth, p.elevation);
  const Camera& cam = v.cam;

  // Ray direction in index units, and the principal axis (ties: the lowest axis).
  Vec3 g;
  for (int a = 0; a < 3; ++a) g[a] = cam.f[a] / sp[a];
  v.m = 0;
  for (int a = 1; a < 3; ++a)
    if (std::abs(g[a]) > std::abs(g[v.m])) v.m = a;
  const int m = v.m;
  v.q[0] = m == 0 ? 1 : 0;
  v.q[1] = m == 2 ? 1 : 2;
  v.n_m = dims[m];

  // Continuous index of the ray origin O = a r + b u (a, b per pixel): o_q = (O_q + C_q) / s_q.
  // At plane k: idx_q = o_q + (k - o_m) * D_q with D_q = g_q / g_m.
  const double W = v.width, H = v.height, px = v.pixel;
  auto origin_index = [&](int a, double col, double row) {
    const double aa = (col + 0.5 - W / 2.0) * px, bb = (H / 2.0 - row - 0.5) * px;
    return (aa * cam.r[a] + bb * cam.u[a] + C[a]) / sp[a];
  };
  double bound = 0;
  for (int s = 0; s < 2; ++s) {
    const int q = v.q[s];
    const double D = g[q] / g[m];
    const double E = origin_index(q, 0, 0) - origin_index(m, 0, 0) * D;
    const double Ec = px * cam.r[q] / sp[q] - (px * cam.r[m] / sp[m]) * D;
    const double Er = -px * cam.u[q] / sp[q] + (px * cam.u[m] / sp[m]) * D;
    bound = std::max(bound, std::abs(E) + std::abs(Ec) * W + std::abs(Er) * H + std::abs(D) * double(v.n_m));
    v.E[s] = to_fixed(E);
    v.Ec[s] = to_fixed(Ec);
    v.Er[s] = to_fixed(Er);
    v.D[s] = to_fixed(D);
    v.lim[s] = (dims[q] - 1) << kFracBits;
  }
  // Keep every fixed-point position well inside 64 bits.
  if (!(bound < 1e9)) {
    std::ostringstream msg;
    msg << "view: pixel size " << px << " mm is absurd for this volume (rays span " << bound << " voxels)";
    throw Error(msg.str());
  }
  return v;
}

}  // namespace mipcast
