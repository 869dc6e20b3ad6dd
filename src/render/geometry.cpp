#include "mipcast/geometry.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "mipcast/error.hpp"

namespace mipcast {

const char* sampling_name(Sampling s) { return s == Sampling::Trilinear ? "trilinear" : "cell"; }

Sampling parse_sampling(const std::string& s) {
  for (Sampling m : {Sampling::Cell, Sampling::Trilinear})
    if (s == sampling_name(m)) return m;
  throw Error("sampling", "unknown sampling '" + s + "' (cell, trilinear)");
}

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
// The larger of a bound and x, NaN when x is NaN: std::max drops a NaN x, so the NaN positions of an absurd spacing
// (1e300 or 1e-310 mm, from a file's header) passed the bound checks and reached the fixed-point arithmetic.
double widen(double bound, double x) { return std::isnan(x) || x > bound ? x : bound; }
}  // namespace

void check_view_params(const ViewParams& p) {
  if (!std::isfinite(p.azimuth) || !std::isfinite(p.elevation))
    throw Error("azimuth", "azimuth and elevation must be finite numbers");
  if (!(p.zoom > 0) || !std::isfinite(p.zoom) || p.zoom > 1e4 || p.zoom < 1e-4)
    throw Error("zoom", "must be in [1e-4, 1e4]");
  if (p.pixel_size < 0 || !std::isfinite(p.pixel_size)) throw Error("pixel size", "must be > 0");
  if (p.width < 0 || p.height < 0 || p.width > 16384 || p.height > 16384)
    throw Error("size", "width and height must be in 1..16384");
  if (!std::isfinite(p.slab) || p.slab < 0 || p.slab > 1e7) throw Error("slab", "thickness must be in 0..1e7 mm");
  if (!std::isfinite(p.slab_offset) || std::abs(p.slab_offset) > 1e7)
    throw Error("slab offset", "must be within +-1e7 mm");
  if (!std::isfinite(p.perspective) || p.perspective < 0 || p.perspective > 170)
    throw Error("perspective", "field of view must be in 0..170 degrees");
  if (!std::isfinite(p.distance) || p.distance < 0 || p.distance > 1e7)
    throw Error("distance", "eye distance must be in 0..1e7 mm");
  // Companions: a value that would be ignored without the parameter it serves is a mistake.
  if (p.slab_offset != 0 && p.slab == 0) throw Error("slab offset", "needs a slab (a thickness > 0)");
  if (p.distance != 0 && p.perspective == 0)
    throw Error("distance", "needs a perspective camera (a field of view > 0)");
  if (p.perspective > 0 && p.zoom_fit)
    throw Error("zoom", "'fit' is not for a perspective camera (give a zoom factor)");
  if (p.perspective > 0 && p.pixel_size > 0)
    throw Error("pixel size", "not for a perspective camera (give a zoom factor)");
  if (p.sampling != Sampling::Cell && p.sampling != Sampling::Trilinear) throw Error("sampling", "unknown sampling");
  if (p.oversample < 1 || p.oversample > kMaxOversample)
    throw Error("oversample", "must be in 1.." + std::to_string(kMaxOversample));
  if (p.sampling == Sampling::Cell && p.oversample != 1)
    throw Error("oversample", "needs trilinear sampling (cell-border sampling takes every voxel plane)");
  if (p.crop)
    for (int a = 0; a < 3; ++a) {
      const std::string lo = std::string(1, "XYZ"[a]) + "0", hi = std::string(1, "XYZ"[a]) + "1";
      if (p.crop_box.lo[a] < 0) throw Error("crop", lo + " = " + std::to_string(p.crop_box.lo[a]) + " is below 0");
      if (p.crop_box.lo[a] > p.crop_box.hi[a]) throw Error("crop", lo + " must not exceed " + hi);
    }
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
  v.cam = make_camera(p.azimuth, p.elevation);
  const Camera& cam = v.cam;
  if (p.pixel_size > 0) {
    v.pixel = p.pixel_size;
  } else if (p.zoom_fit) {
    // The box's projection onto (r, u) is symmetric about the centre: the farthest corner on each image axis.
    double ea = 0, eb = 0;
    for (int corner = 0; corner < 8; ++corner) {
      double A = 0, Bu = 0;
      for (int a = 0; a < 3; ++a) {
        const double X = (corner >> a) & 1 ? C[a] : -C[a];
        A += X * cam.r[a];
        Bu += X * cam.u[a];
      }
      ea = std::max(ea, std::abs(A));
      eb = std::max(eb, std::abs(Bu));
    }
    v.pixel = std::max({2 * ea / v.width, 2 * eb / v.height, 1e-9 * diag});
  } else {
    v.pixel = diag / (p.zoom * std::max(v.width, v.height));
  }
  v.mode = p.mode;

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
    bound = widen(bound, std::abs(E) + std::abs(Ec) * W + std::abs(Er) * H + std::abs(D) * double(v.n_m));
    v.E[s] = to_fixed(E);
    v.Ec[s] = to_fixed(Ec);
    v.Er[s] = to_fixed(Er);
    v.D[s] = to_fixed(D);
  }
  // The samples that exist: the volume, or the crop box (checked against the volume).
  for (int a = 0; a < 3; ++a) {
    v.box.lo[a] = p.crop ? p.crop_box.lo[a] : 0;
    v.box.hi[a] = p.crop ? p.crop_box.hi[a] : dims[a] - 1;
    if (v.box.hi[a] > dims[a] - 1)
      throw Error("crop", std::string(1, "XYZ"[a]) + "1 = " + std::to_string(v.box.hi[a]) +
                              " is outside the volume (indices 0.." + std::to_string(dims[a] - 1) + ")");
  }
  v.k_lo = v.box.lo[m];
  v.k_hi = v.box.hi[m];
  for (int s = 0; s < 2; ++s) {
    v.lo[s] = v.box.lo[v.q[s]] << kFracBits;
    v.hi[s] = v.box.hi[v.q[s]] << kFracBits;
  }
  // Slab: the distance along f of the sample at plane k of pixel (c, r), from X_m = k s_m - C_m on the ray
  // X = a r + b u + t f:  t = (k s_m - C_m - a r_m - b u_m) / f_m, linear in (c, r, k).
  if (p.slab > 0) {
    v.has_slab = true;
    const double fm = cam.f[m];
    const double e = (-C[m] - (0.5 - W / 2.0) * px * cam.r[m] - (H / 2.0 - 0.5) * px * cam.u[m]) / fm;
    const double ec = -px * cam.r[m] / fm, er = px * cam.u[m] / fm, d = sp[m] / fm;
    bound = widen(bound, std::abs(e) + std::abs(ec) * W + std::abs(er) * H + std::abs(d) * double(v.n_m) +
                             std::abs(p.slab_offset) + p.slab);
    v.S = {to_fixed(e), to_fixed(ec), to_fixed(er), to_fixed(d)};
    v.slab_lo = to_fixed(p.slab_offset - p.slab / 2);
    v.slab_hi = to_fixed(p.slab_offset + p.slab / 2);
  }
  v.dims = dims;
  v.spacing = sp;
  v.C = C;
  // Trilinear sampling (docs/geometry.md): samples step mm apart along each ray. Pixel (c, r)'s sample j lies at
  // t = (j - J + 1/2) step + r px kappa along f from its origin: kappa = tan e (the sample planes are vertical, so
  // the samples of an image column share x and y: the x and y row steps are exactly 0) when |e| <= 45 degrees, else
  // 0 (planes perpendicular to f). J covers the bounding sphere (radius diag / 2) for every row.
  v.sampling = p.sampling;
  v.oversample = p.oversample;
  if (p.sampling == Sampling::Trilinear) {
    v.step = std::min({sp[0], sp[1], sp[2]}) / p.oversample;
    const bool vertical = std::abs(cam.f[2]) <= std::abs(cam.u[2]);  // |sin e| <= |cos e|
    const double kappa = vertical ? -cam.f[2] / cam.u[2] : 0.0;
    const double reach = p.perspective > 0 ? 0.0 : diag / 2 + H * px * std::abs(kappa);
    const double samples = std::ceil(reach / v.step + 0.5);
    if (!(samples < 1e9)) {
      std::ostringstream msg;
      msg << "view: sample step " << v.step << " mm is absurd for this volume (rays take " << samples << " samples)";
      throw Error(msg.str());
    }
    const int64_t J = int64_t(samples);
    v.tri_count = 2 * J;
    if (p.perspective <= 0) {
      for (int a = 0; a < 3; ++a) {
        const double e = origin_index(a, 0, 0) + (0.5 - double(J)) * v.step * cam.f[a] / sp[a];
        const double ec = px * cam.r[a] / sp[a], d = v.step * cam.f[a] / sp[a];
        const double er = vertical && a < 2 ? 0.0 : (-px * cam.u[a] + px * kappa * cam.f[a]) / sp[a];
        bound = widen(bound, std::abs(e) + std::abs(ec) * W + std::abs(er) * H + std::abs(d) * double(v.tri_count));
        v.tri[a] = {to_fixed(e), to_fixed(ec), to_fixed(er), to_fixed(d)};
      }
      v.tri_slab = {to_fixed((0.5 - double(J)) * v.step), 0, to_fixed(px * kappa), to_fixed(v.step)};
    }
  }
  if (p.perspective > 0) {
    const double R = diag / 2;
    v.perspective = true;
    v.eye_distance = p.distance > 0 ? p.distance : std::max(R, 1e-9) / std::sin(p.perspective * M_PI / 360.0);
    for (int a = 0; a < 3; ++a) v.eye[a] = -v.eye_distance * cam.f[a];
    v.tan_pixel = 2 * std::tan(p.perspective * M_PI / 360.0) / (p.zoom * std::max(v.width, v.height));
    return v;  // per-ray positions: ray(c, r)
  }
  // Keep every fixed-point position well inside 64 bits.
  if (!(bound < 1e9)) {
    std::ostringstream msg;
    msg << "view: pixel size " << px << " mm is absurd for this volume (rays span " << bound << " voxels)";
    throw Error(msg.str());
  }
  return v;
}

Ray ViewSetup::ray(int c, int r) const {
  Ray ray;
  if (!perspective) {
    ray.m = m;
    for (int s = 0; s < 2; ++s) {
      ray.q[s] = q[s];
      ray.E[s] = E[s] + c * Ec[s] + r * Er[s];
      ray.D[s] = D[s];
    }
    if (has_slab) {
      ray.has_slab = true;
      ray.slab_e = S.e + c * S.ec + r * S.er;
      ray.slab_d = S.d;
    }
  } else {
    // Direction d = f + a' r + b' u (a', b': the pixel centre on the image plane at unit distance), in index units
    // g = d / s; principal axis and in-plane axes as for parallel views. From the eye's index e, on plane k:
    // idx_q = e_q + (k - e_m) D_q with D_q = g_q / g_m; the distance travelled is t = (k - e_m) / g_m (|d| >= 1 mm
    // per unit t), and the distance along f from the centre plane is t - eye_distance (d . f = 1).
    const double a = (c + 0.5 - width / 2.0) * tan_pixel, b = (height / 2.0 - r - 0.5) * tan_pixel;
    Vec3 g, e;
    for (int x = 0; x < 3; ++x) {
      g[x] = (cam.f[x] + a * cam.r[x] + b * cam.u[x]) / spacing[x];
      e[x] = (eye[x] + C[x]) / spacing[x];
    }
    int mm = 0;
    for (int x = 1; x < 3; ++x)
      if (std::abs(g[x]) > std::abs(g[mm])) mm = x;
    ray.m = mm;
    ray.q[0] = mm == 0 ? 1 : 0;
    ray.q[1] = mm == 2 ? 1 : 2;
    const double n = double(dims[mm]);
    double bound = 0;
    for (int s = 0; s < 2; ++s) {
      const double D = g[ray.q[s]] / g[mm], E = e[ray.q[s]] - e[mm] * D;
      bound = widen(bound, std::abs(E) + std::abs(D) * n);
      ray.E[s] = to_fixed(E);
      ray.D[s] = to_fixed(D);
    }
    const double fe = -e[mm] / g[mm], fd = 1 / g[mm];
    if (!(bound < 1e9) || !(std::abs(fe) + std::abs(fd) * n + eye_distance < 1e8)) {
      ray.empty = true;
      return ray;
    }
    ray.has_front = true;
    ray.front_e = to_fixed(fe);
    ray.front_d = to_fixed(fd);
    if (has_slab) {
      ray.has_slab = true;
      ray.slab_e = to_fixed(fe - eye_distance);
      ray.slab_d = ray.front_d;
    }
  }
  ray.k_lo = box.lo[ray.m];
  ray.k_hi = box.hi[ray.m];
  for (int s = 0; s < 2; ++s) {
    ray.lo[s] = box.lo[ray.q[s]] << kFracBits;
    ray.hi[s] = box.hi[ray.q[s]] << kFracBits;
  }
  ray.slab_lo = slab_lo;
  ray.slab_hi = slab_hi;
  return ray;
}

TriRay ViewSetup::tri_ray(int c, int r) const {
  TriRay ray;
  if (!perspective) {
    for (int a = 0; a < 3; ++a) {
      ray.E[a] = tri[a].e + c * tri[a].ec + r * tri[a].er;
      ray.D[a] = tri[a].d;
    }
    ray.count = tri_count;
    if (has_slab) {
      ray.has_slab = true;
      ray.slab_e = tri_slab.e + c * tri_slab.ec + r * tri_slab.er;
      ray.slab_d = tri_slab.d;
    }
  } else {
    // Unit direction w = dir / |dir| (dir = f + a' r + b' u); sample j at eye + (j0 + j + 1/2) step w, from just
    // before the bounding sphere (radius R) to just after it: j0 = max(0, floor((d - R) / step - 1/2)). Its
    // distance along f from the centre plane is (j0 + j + 1/2) step / |dir| - eye_distance.
    const double a = (c + 0.5 - width / 2.0) * tan_pixel, b = (height / 2.0 - r - 0.5) * tan_pixel;
    Vec3 dir;
    for (int x = 0; x < 3; ++x) dir[x] = cam.f[x] + a * cam.r[x] + b * cam.u[x];
    const double len = std::sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
    const double R = std::sqrt(C[0] * C[0] + C[1] * C[1] + C[2] * C[2]);
    const double j0 = std::max(0.0, std::floor((eye_distance - R) / step - 0.5));
    const double count = std::ceil((eye_distance + R) / step + 0.5) - j0 + 1;
    const double t0 = (j0 + 0.5) * step;
    double bound = 0;
    for (int x = 0; x < 3; ++x) {
      const double e = (eye[x] + C[x] + t0 * dir[x] / len) / spacing[x], d = step * dir[x] / len / spacing[x];
      bound = widen(bound, std::abs(e) + std::abs(d) * count);
      ray.E[x] = to_fixed(e);
      ray.D[x] = to_fixed(d);
    }
    if (!(bound < 1e9) || !(count < 1e9)) {
      ray.empty = true;
      return ray;
    }
    ray.count = int64_t(count);
    if (has_slab) {
      ray.has_slab = true;
      ray.slab_e = to_fixed(t0 / len - eye_distance);
      ray.slab_d = to_fixed(step / len);
    }
  }
  for (int x = 0; x < 3; ++x) {
    ray.lo[x] = box.lo[x] << kFracBits;
    ray.hi[x] = box.hi[x] << kFracBits;
  }
  ray.slab_lo = slab_lo;
  ray.slab_hi = slab_hi;
  return ray;
}

}  // namespace mipcast
