// Volume rendering: transfer functions (presets, JSON), their tables, and the reference renderer (docs/geometry.md,
// "Volume rendering").
#include "src/render/vrt.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mipcast/error.hpp"
#include "mipcast/sampling.hpp"
#include "mipcast/schedule.hpp"
#include "src/render/accurate.hpp"
#include "src/render/ordered_samples.hpp"

namespace mipcast {

namespace {

struct Preset {
  const char* name;
  const char* units;
  std::vector<CurvePoint> opacity;
  std::vector<ColorPoint> color;
};

// Point values after the clinical presets of 3D Slicer's volume rendering module (CT-AAA, CT-Soft-Tissue, CT-Lung,
// CT-Cardiac, MR-Angio, MR-Default; docs/vrt.md). ct-bone is its CT-Bone with the opacity ramp from 255 HU, so that
// soft tissue stays clear.
const std::vector<Preset>& presets() {
  static const std::vector<Preset> p = {
      {"ct-bone",
       "HU",
       {{-3024, 0}, {255, 0}, {1126, 0.72}, {3071, 0.71}},
       {{-3024, {0, 0, 0}},
        {255, {0.729412, 0.254902, 0.301961}},
        {1126, {0.905882, 0.815686, 0.552941}},
        {3071, {1, 1, 1}}}},
      {"ct-angio",
       "HU",
       {{-3024, 0}, {143.556, 0}, {166.222, 0.686275}, {214.389, 0.696078}, {419.736, 0.833333}, {3071, 0.803922}},
       {{-3024, {0, 0, 0}},
        {143.556, {0.615686, 0.356863, 0.184314}},
        {166.222, {0.882353, 0.603922, 0.290196}},
        {214.389, {1, 1, 1}},
        {419.736, {1, 0.937033, 0.954531}},
        {3071, {0.827451, 0.658824, 1}}}},
      {"ct-soft",
       "HU",
       {{-2048, 0}, {-167.01, 0}, {-160, 0.4}, {240, 0.4}, {3071, 0.4}},
       {{-2048, {0, 0, 0}}, {-167.01, {0, 0, 0}}, {-160, {0.0556, 0, 0}}, {240, {1, 1, 1}}, {3071, {1, 1, 1}}}},
      {"ct-lung",
       "HU",
       {{-1000, 0}, {-600, 0}, {-599, 0.15}, {-400, 0.15}, {-399, 0}, {2952, 0}},
       {{-1000, {0.3, 0.3, 1}},
        {-600, {0, 0, 1}},
        {-530, {0.134704, 0.781726, 0.0724558}},
        {-460, {0.929244, 1, 0.109473}},
        {-400, {0.888889, 0.254949, 0.0240258}},
        {2952, {1, 0.3, 0.3}}}},
      {"ct-cardiac",
       "HU",
       {{-3024, 0}, {-77.6875, 0}, {94.9518, 0.285714}, {179.052, 0.553571}, {260.439, 0.848214}, {3071, 0.875}},
       {{-3024, {0, 0, 0}},
        {-77.6875, {0.54902, 0.25098, 0.14902}},
        {94.9518, {0.882353, 0.603922, 0.290196}},
        {179.052, {1, 0.937033, 0.954531}},
        {260.439, {0.615686, 0, 0}},
        {3071, {0.827451, 0.658824, 1}}}},
      {"mr-angio",
       "",
       {{-2048, 0}, {151.354, 0}, {158.279, 0.437198}, {190.112, 0.686275}, {200.873, 0.766667}, {3661, 1}},
       {{-2048, {0, 0, 0}},
        {151.354, {0, 0, 0}},
        {158.279, {0.749996, 0.376, 0}},
        {190.112, {1, 0.866667, 0.733333}},
        {200.873, {0.937033, 0.937033, 0.937033}},
        {3661, {1, 1, 1}}}},
      {"mr-default",
       "",
       {{0, 0}, {20, 0}, {40, 0.15}, {120, 0.3}, {220, 0.375}, {1024, 0.5}},
       {{0, {0, 0, 0}},
        {20, {0.168627, 0, 0}},
        {40, {0.403922, 0.145098, 0.0784314}},
        {120, {0.780392, 0.607843, 0.380392}},
        {220, {0.847059, 0.835294, 0.788235}},
        {1024, {1, 1, 1}}}},
  };
  return p;
}

// Piecewise linear in double, constant beyond the ends.
template <class P, class Y>
double curve_at(const std::vector<P>& pts, double v, const Y& y) {
  if (v <= pts.front().value) return y(pts.front());
  for (size_t i = 1; i < pts.size(); ++i)
    if (v < pts[i].value) {
      const double w = (v - pts[i - 1].value) / (pts[i].value - pts[i - 1].value);
      return y(pts[i - 1]) + (y(pts[i]) - y(pts[i - 1])) * w;
    }
  return y(pts.back());
}

bool finite(double x) { return std::isfinite(x); }

template <class P>
void check_sorted(const std::vector<P>& pts, const std::string& what) {
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!finite(pts[i].value)) throw Error("transfer function", what + ": a value that is not a number");
    if (i > 0 && !(pts[i].value > pts[i - 1].value)) {
      std::ostringstream m;
      m << what << ": values must increase (" << pts[i - 1].value << " then " << pts[i].value << ")";
      throw Error("transfer function", m.str());
    }
  }
}

void check_unit(double y, const std::string& what) {
  if (!(y >= 0 && y <= 1)) throw Error("transfer function", what + " must be in [0, 1]");
}

}  // namespace

std::vector<std::string> transfer_function_presets() {
  std::vector<std::string> n;
  for (const Preset& p : presets()) n.push_back(p.name);
  return n;
}

TransferFunction transfer_function_preset(const std::string& name) {
  for (const Preset& p : presets())
    if (name == p.name) {
      TransferFunction tf;
      tf.name = p.name;
      tf.units = p.units;
      tf.opacity = p.opacity;
      tf.color = p.color;
      return tf;
    }
  std::string all;
  for (const Preset& p : presets()) all += std::string(all.empty() ? "" : ", ") + p.name;
  throw Error("transfer function", "'" + name + "' is neither a preset (" + all + ") nor a .json file");
}

void check_transfer_function(const TransferFunction& tf) {
  if (tf.opacity.empty()) throw Error("transfer function", "no opacity points");
  if (tf.color.empty()) throw Error("transfer function", "no colour points");
  check_sorted(tf.opacity, "opacity");
  check_sorted(tf.color, "color");
  check_sorted(tf.gradient_opacity, "gradient_opacity");
  for (const CurvePoint& p : tf.opacity) check_unit(p.y, "opacity");
  for (const ColorPoint& p : tf.color)
    for (double c : p.rgb) check_unit(c, "color");
  for (const CurvePoint& p : tf.gradient_opacity) {
    check_unit(p.y, "gradient_opacity");
    if (p.value < 0) throw Error("transfer function", "gradient_opacity: a gradient magnitude below 0");
  }
}

TransferFunction parse_transfer_function(const std::string& text, const std::string& name) {
  using nlohmann::json;
  auto fail = [&](const std::string& what) { return Error(name + ": not a transfer function: " + what); };
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    std::string m = e.what();
    if (const size_t at = m.find("] "); at != std::string::npos) m = m.substr(at + 2);
    throw fail(m);
  }
  if (!j.is_object()) throw fail("the top level must be an object");
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != "name" && it.key() != "units" && it.key() != "opacity" && it.key() != "color" &&
        it.key() != "gradient_opacity")
      throw fail("unknown field '" + it.key() + "'");
  TransferFunction tf;
  auto text_field = [&](const char* key, std::string& out) {
    if (!j.contains(key)) return;
    if (!j[key].is_string()) throw fail(std::string(key) + " must be a string");
    out = j[key].get<std::string>();
  };
  text_field("name", tf.name);
  text_field("units", tf.units);
  auto rows = [&](const char* key, size_t width, bool required) {
    std::vector<std::vector<double>> out;
    if (!j.contains(key)) {
      if (required) throw fail(std::string("no ") + key);
      return out;
    }
    const json& a = j[key];
    if (!a.is_array() || (required && a.empty())) throw fail(std::string(key) + " must be a non-empty array");
    for (const json& row : a) {
      if (!row.is_array() || row.size() != width)
        throw fail(std::string(key) + ": each point must be an array of " + std::to_string(width) + " numbers");
      std::vector<double> r;
      for (const json& x : row) {
        if (!x.is_number()) throw fail(std::string(key) + ": each point must be an array of numbers");
        r.push_back(x.get<double>());
      }
      out.push_back(r);
    }
    return out;
  };
  for (const auto& r : rows("opacity", 2, true)) tf.opacity.push_back({r[0], r[1]});
  for (const auto& r : rows("color", 4, true)) tf.color.push_back({r[0], {r[1], r[2], r[3]}});
  for (const auto& r : rows("gradient_opacity", 2, false)) tf.gradient_opacity.push_back({r[0], r[1]});
  try {
    check_transfer_function(tf);
  } catch (const Error& e) {
    throw fail(e.detail());
  }
  if (tf.name.empty()) tf.name = name;
  return tf;
}

TransferFunction load_transfer_function(const std::string& preset_or_path) {
  const std::string& s = preset_or_path;
  const bool file = s.size() >= 5 && s.compare(s.size() - 5, 5, ".json") == 0;
  if (!file) return transfer_function_preset(s);
  std::ifstream in(s, std::ios::binary);
  if (!in) throw Error(s + ": cannot open: " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Error(s + ": cannot read");
  return parse_transfer_function(text.str(), s);
}

std::string transfer_function_json(const TransferFunction& tf) {
  // One point per line.
  using nlohmann::json;
  std::string out = "{\n  \"name\": " + json(tf.name).dump() + ",\n  \"units\": " + json(tf.units).dump();
  auto rows = [&](const char* key, const std::vector<json>& points) {
    out += std::string(",\n  \"") + key + "\": [";
    for (size_t i = 0; i < points.size(); ++i) out += (i ? ",\n    " : "\n    ") + points[i].dump();
    out += "\n  ]";
  };
  std::vector<json> o, c, g;
  for (const CurvePoint& p : tf.opacity) o.push_back({p.value, p.y});
  for (const ColorPoint& p : tf.color) c.push_back({p.value, p.rgb[0], p.rgb[1], p.rgb[2]});
  for (const CurvePoint& p : tf.gradient_opacity) g.push_back({p.value, p.y});
  rows("opacity", o);
  rows("color", c);
  if (!g.empty()) rows("gradient_opacity", g);
  return out + "\n}\n";
}

TransferFunction moved(const TransferFunction& tf, double shift, double scale) {
  if (!finite(shift)) throw Error("tf shift", "must be a finite number");
  if (!(scale > 0) || !finite(scale)) throw Error("tf scale", "must be > 0");
  if (shift == 0 && scale == 1) return tf;
  const double c = (tf.opacity.front().value + tf.opacity.back().value) / 2;
  TransferFunction out = tf;
  auto move = [&](double v) { return c + (v - c) * scale + shift; };
  for (CurvePoint& p : out.opacity) p.value = move(p.value);
  for (ColorPoint& p : out.color) p.value = move(p.value);
  try {
    check_transfer_function(out);
  } catch (const Error&) {
    throw Error(scale != 1 ? "tf scale" : "tf shift", "moves the transfer function's points together or beyond range");
  }
  return out;
}

std::string transfer_function_warning(const TransferFunction& tf, const VolumeInfo& info) {
  if (tf.units != "HU") return "";
  // CT in HU holds air near -1000 (or the scanner's padding below it) and rarely exceeds a few thousand.
  const double lo = info.min_physical(), hi = info.max_physical();
  if (lo <= -500 && lo >= -3100 && hi <= 40000) return "";
  std::ostringstream w;
  w << "transfer function " << tf.name << " is for CT in HU, but the volume's values span " << lo << " .. " << hi
    << " (no air near -1000): its colours may not suit it";
  return w.str();
}

void check_vrt_params(const VrtParams& p) {
  check_transfer_function(p.tf);
  const Shading& s = p.shading;
  for (float x : {s.ambient, s.diffuse, s.specular, s.power})
    if (!(x >= 0) || !std::isfinite(x)) throw Error("shading", "ambient, diffuse, specular and power must be >= 0");
  for (float b : p.background)
    if (!(b >= 0 && b <= 1)) throw Error("background", "each channel must be in [0, 1]");
}

VrtTable make_vrt_table(const VrtParams& p, const VolumeInfo& info) {
  check_vrt_params(p);
  VrtTable t;
  t.lo = info.min_raw;
  t.hi = std::max(info.min_raw, info.max_raw);
  const size_t n = size_t(t.hi - t.lo) + 1;
  t.rgba.resize(n);
  t.opaque_before.assign(n + 1, 0);
  for (size_t i = 0; i < n; ++i) {
    const double v = info.map.physical(int32_t(t.lo + i) - info.bias());
    auto& e = t.rgba[i];
    for (int c = 0; c < 3; ++c)
      e[size_t(c)] = float(curve_at(p.tf.color, v, [c](const ColorPoint& q) { return q.rgb[size_t(c)]; }));
    e[3] = float(curve_at(p.tf.opacity, v, [](const CurvePoint& q) { return q.y; }));
    t.opaque_before[i + 1] = t.opaque_before[i] + (e[3] > 0 ? 1 : 0);
  }
  for (const CurvePoint& q : p.tf.gradient_opacity) {
    t.gradient_opacity.x.push_back(float(q.value));
    t.gradient_opacity.y.push_back(float(q.y));
  }
  t.shading = p.shading;
  t.slope = float(info.map.slope);
  t.reference_step = std::min({info.spacing[0], info.spacing[1], info.spacing[2]});
  for (int a = 0; a < 3; ++a) t.inv2s[a] = float(info.map.slope / (2 * info.spacing[size_t(a)]));
  t.dims = info.dims;
  return t;
}

Vec3 ray_direction(const ViewSetup& view, int c, int r) {
  const Camera& cam = view.cam;
  if (!view.perspective) return cam.f;
  const double a = (c + 0.5 - view.width / 2.0) * view.tan_pixel, b = (view.height / 2.0 - r - 0.5) * view.tan_pixel;
  Vec3 w;
  for (int x = 0; x < 3; ++x) w[size_t(x)] = cam.f[size_t(x)] + a * cam.r[size_t(x)] + b * cam.u[size_t(x)];
  const double len = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
  for (double& x : w) x /= len;
  return w;
}

ColorImage compose_vrt_parts(const ViewSetup& view, int axis, const std::vector<const ColorImage*>& parts) {
  if (parts.empty()) throw Error("parts", "no part image to composite");
  if (axis < 0 || axis > 2) throw Error("parts", "the split axis must be 0, 1 or 2");
  for (const ColorImage* im : parts)
    if (!im || im->width != view.width || im->height != view.height ||
        im->rgba.size() != size_t(view.width) * size_t(view.height) * 4)
      throw Error("parts", "a part's image is not of the view's size");
  ColorImage out;
  out.width = view.width;
  out.height = view.height;
  out.rgba.assign(size_t(view.width) * size_t(view.height) * 4, 0.0f);
  const size_t n = parts.size();
  for (int r = 0; r < view.height; ++r)
    for (int c = 0; c < view.width; ++c) {
      const bool forward = ray_direction(view, c, r)[size_t(axis)] >= 0;
      const size_t at = (size_t(r) * size_t(view.width) + size_t(c)) * 4;
      float* o = &out.rgba[at];
      for (size_t j = 0; j < n && o[3] < kTerminationOpacity; ++j) {
        const float* x = &parts[forward ? j : n - 1 - j]->rgba[at];
        const float w = 1.0f - o[3];
        for (int i = 0; i < 4; ++i) o[i] = o[i] + w * x[i];
      }
    }
  return out;
}

VrtRay vrt_ray(const ViewSetup& view, const VrtTable& t, int c, int r, int m) {
  VrtRay ray;
  const Vec3 w = ray_direction(view, c, r);
  const double step =
      view.sampling == Sampling::Trilinear ? view.step : view.spacing[size_t(m)] / std::abs(w[size_t(m)]);
  ray.ratio = float(step / t.reference_step);
  for (int x = 0; x < 3; ++x) ray.light[x] = float(-w[size_t(x)]);
  return ray;
}

std::vector<uint8_t> ColorImage::rgb8(const std::array<float, 3>& background) const {
  std::vector<uint8_t> out(size_t(width) * size_t(height) * 3);
  for (size_t i = 0; i < size_t(width) * size_t(height); ++i) {
    const float* p = &rgba[4 * i];
    for (int c = 0; c < 3; ++c) {
      const float v = std::clamp(p[c] + (1.0f - p[3]) * background[size_t(c)], 0.0f, 1.0f);
      out[3 * i + size_t(c)] = uint8_t(int(v * 255.0f + 0.5f));
    }
  }
  return out;
}

ColorImage render_vrt_reference(const Volume& vol, const ViewSetup& view, const VrtParams& p) {
  if (view.dims != vol.dims) throw Error("view", "made for another volume");
  const VrtTable t = make_vrt_table(p, volume_info(vol));
  ColorImage img;
  img.width = view.width;
  img.height = view.height;
  img.rgba.assign(size_t(view.width) * size_t(view.height) * 4, 0.0f);
  auto voxel = [&](int64_t x, int64_t y, int64_t z) { return vol.at(x, y, z); };
  for (int r = 0; r < view.height; ++r) {
    for (int c = 0; c < view.width; ++c) {
      VrtPixel px;
      if (view.sampling == Sampling::Trilinear) {
        const VrtRay vr = vrt_ray(view, t, c, r, 0);
        for_each_tri_sample(vol, view.tri_ray(c, r), [&](const TriSample& s) {
          vrt_sample(
              t, vr, s.value, [&](float* g) { tri_gradient(voxel, t, s.i0, s.i1, s.w, g); }, px);
          return !px.done;
        });
      } else {
        const Ray ray = view.ray(c, r);
        const VrtRay vr = vrt_ray(view, t, c, r, ray.m);
        for_each_cell_sample(vol, view, ray, c, r, [&](const CellSample& s) {
          vrt_sample(
              t, vr, s.value,
              [&](float* g) { cell_gradient(voxel, t, s.m, s.qu, s.qv, s.k, s.iu, s.iu1, s.iv, s.iv1, s.wu, s.wv, g); },
              px);
          return !px.done;
        });
      }
      float* o = &img.rgba[(size_t(r) * size_t(view.width) + size_t(c)) * 4];
      o[0] = px.c[0], o[1] = px.c[1], o[2] = px.c[2], o[3] = px.a;
    }
  }
  return img;
}

std::vector<double> render_vrt_accurate(const Volume& vol, const ViewSetup& view, const VrtParams& p,
                                        const AccurateOptions& opt) {
  if (view.sampling != Sampling::Trilinear) throw Error("sampling", "the accurate renderer samples trilinearly");
  if (view.dims != vol.dims) throw Error("view", "made for another volume");
  check_vrt_params(p);
  const TransferFunction& tf = p.tf;
  const double ref = std::min({vol.spacing[0], vol.spacing[1], vol.spacing[2]});
  const double ratio = view.step / ref, slope = vol.map.slope;
  const int32_t bias = vol.bias();
  const Shading& sh = p.shading;
  std::vector<double> out(size_t(view.width) * size_t(view.height) * 4, 0.0);
  // Central differences at a voxel (neighbours clamped), then trilinear in double at the continuous index.
  auto gradient = [&](const double* idx, double* g) {
    int64_t i0[3];
    double w[3];
    for (int a = 0; a < 3; ++a) {
      i0[a] = std::min(int64_t(std::floor(idx[a])), vol.dims[a] - 1);
      w[a] = idx[a] - double(i0[a]);
    }
    g[0] = g[1] = g[2] = 0;
    for (int corner = 0; corner < 8; ++corner) {
      double weight = 1;
      int64_t i[3];
      for (int a = 0; a < 3; ++a) {
        const bool up = (corner >> a) & 1;
        i[a] = std::min(i0[a] + (up ? 1 : 0), vol.dims[a] - 1);
        weight *= up ? w[a] : 1 - w[a];
      }
      if (weight == 0) continue;
      for (int a = 0; a < 3; ++a) {
        int64_t lo[3] = {i[0], i[1], i[2]}, hi[3] = {i[0], i[1], i[2]};
        lo[a] = std::max<int64_t>(i[a] - 1, 0);
        hi[a] = std::min<int64_t>(i[a] + 1, vol.dims[a] - 1);
        const double d = double(vol.at(hi[0], hi[1], hi[2])) - double(vol.at(lo[0], lo[1], lo[2]));
        g[a] += weight * d * slope / (2 * vol.spacing[a]);
      }
    }
  };
  accurate_rows(view, opt, [&](int c, int r) {
    const AccurateRay ray = accurate_ray(view, c, r);
    double C[3] = {0, 0, 0}, A = 0;
    for (int64_t j = 0; j < ray.count && A < kTerminationOpacity; ++j) {
      double idx[3];
      if (!accurate_sample(view, ray, j, idx)) continue;
      const double x = slope * (accurate_value(vol, idx) - bias) + vol.map.intercept;
      double alpha = curve_at(tf.opacity, x, [](const CurvePoint& q) { return q.y; });
      if (!(alpha > 0)) continue;
      alpha = 1 - std::pow(1 - alpha, ratio);
      double rgb[3];
      for (int k = 0; k < 3; ++k) rgb[k] = curve_at(tf.color, x, [k](const ColorPoint& q) { return q.rgb[size_t(k)]; });
      if (sh.on || !tf.gradient_opacity.empty()) {
        double g[3];
        gradient(idx, g);
        const double len = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        if (!tf.gradient_opacity.empty())
          alpha *= curve_at(tf.gradient_opacity, len, [](const CurvePoint& q) { return q.y; });
        if (sh.on) {
          double d = 1, spec = 0;
          if (len > 0) {
            d = std::min(std::abs(g[0] * ray.w[0] + g[1] * ray.w[1] + g[2] * ray.w[2]) / len, 1.0);
            spec = sh.specular * std::pow(d, double(sh.power));
          }
          for (double& v : rgb) v = v * (sh.ambient + sh.diffuse * d) + spec;
        }
      }
      const double t = (1 - A) * alpha;
      for (int k = 0; k < 3; ++k) C[k] += t * rgb[k];
      A += t;
    }
    double* o = &out[(size_t(r) * size_t(view.width) + size_t(c)) * 4];
    o[0] = C[0], o[1] = C[1], o[2] = C[2], o[3] = A;
  });
  return out;
}

}  // namespace mipcast
