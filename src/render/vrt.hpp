#pragma once
// Internal: the volume rendering definition's arithmetic (docs/geometry.md, "Volume rendering"), shared by the
// reference and the fast engine so that both do the same float operations in the same order.
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/vrt.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// A curve in float, evaluated in float (the gradient-opacity factor).
struct FloatCurve {
  std::vector<float> x, y;
  float at(float v) const {
    if (v <= x.front()) return y.front();
    for (size_t i = 1; i < x.size(); ++i)
      if (v < x[i]) return y[i - 1] + (y[i] - y[i - 1]) * ((v - x[i - 1]) / (x[i] - x[i - 1]));
    return y.back();
  }
};

/// The transfer function tabulated over a volume's raw values lo..hi (the samples are raw values, docs/geometry.md):
/// colour and opacity per raw value, and which value ranges hold any opacity.
struct VrtTable {
  uint16_t lo = 0, hi = 0;
  std::vector<std::array<float, 4>> rgba;  // [raw - lo]: red, green, blue, opacity per reference step
  std::vector<uint32_t> opaque_before;     // [i]: entries below i with opacity > 0
  FloatCurve gradient_opacity;             // empty: none
  Shading shading;
  float slope = 1;                      // physical units per raw unit
  float inv2s[3] = {0.5f, 0.5f, 0.5f};  // slope / (2 spacing): central differences in units per mm
  double reference_step = 1;            // mm: the smallest spacing
  std::array<int64_t, 3> dims{};
  bool needs_gradient() const { return shading.on || !gradient_opacity.x.empty(); }
  const float* entry(uint16_t raw) const { return rgba[size_t(raw - lo)].data(); }
  /// Whether any raw value in [a, b] has opacity (a block whose voxels lie in [a, b] adds nothing otherwise).
  bool any_opaque(uint16_t a, uint16_t b) const {
    a = std::max(a, lo), b = std::min(b, hi);
    return a <= b && opaque_before[size_t(b - lo) + 1] > opaque_before[size_t(a - lo)];
  }
};

/// Throws Error naming "transfer function" when its points are not sorted or out of range.
void check_transfer_function(const TransferFunction& tf);
/// The table of `p`'s transfer function for a volume described by `info` (its value map and raw range).
VrtTable make_vrt_table(const VrtParams& p, const VolumeInfo& info);

/// The opacity of one sample `step` mm long from the opacity `a` per reference step: 1 - (1 - a)^(step / ref).
inline float corrected_opacity(float a, float ratio) {
  if (ratio == 1.0f) return a;
  return 1.0f - std::pow(1.0f - a, ratio);
}

/// What a ray's samples share: the ratio of their step to the reference step, and the light direction (towards the
/// eye, unit, mm frame).
struct VrtRay {
  float ratio = 1;
  float light[3] = {0, 0, 1};
  const float* corrected = nullptr;  // per raw value - lo: corrected_opacity(alpha, ratio), when tabulated
};

/// The unit direction of pixel (c, r)'s ray (mm frame), as tri_ray and render_accurate define it.
Vec3 ray_direction(const ViewSetup& view, int c, int r);
/// The ray's shared values for pixel (c, r): its step (cell sampling: the principal axis' spacing over the
/// direction's component along it; trilinear: the view's step) over the reference step, and its light.
VrtRay vrt_ray(const ViewSetup& view, const VrtTable& t, int c, int r, int m);

/// A pixel being composited front to back.
struct VrtPixel {
  float c[3] = {0, 0, 0};
  float a = 0;
  bool done = false;
};

/// The central-difference gradient at voxel (x, y, z) in units per mm, neighbours clamped to the volume; `voxel` reads
/// a raw value at clamped indices.
template <class V>
inline void voxel_gradient(const V& voxel, const VrtTable& t, int64_t x, int64_t y, int64_t z, float* g) {
  const int64_t i[3] = {x, y, z};
  for (int a = 0; a < 3; ++a) {
    int64_t lo[3] = {i[0], i[1], i[2]}, hi[3] = {i[0], i[1], i[2]};
    lo[a] = std::max<int64_t>(i[a] - 1, 0);
    hi[a] = std::min<int64_t>(i[a] + 1, t.dims[a] - 1);
    const int32_t d = int32_t(voxel(hi[0], hi[1], hi[2])) - int32_t(voxel(lo[0], lo[1], lo[2]));
    g[a] = float(d) * t.inv2s[a];
  }
}

inline float lerp(float a, float b, float w) { return a + (b - a) * w; }

/// x^p for the specular term: by repeated squaring (from the lowest bit of p up) when p is an integer in 0..1024,
/// else std::pow.
inline float specular_power(float x, float p) {
  if (!(p >= 0.0f && p <= 1024.0f && p == float(int(p)))) return std::pow(x, p);
  float r = 1.0f, b = x;
  for (int e = int(p); e > 0; e >>= 1) {
    if (e & 1) r = r * b;
    b = b * b;
  }
  return r;
}

/// A cell sample's gradient: the voxel gradients of its 4 voxels (on plane k of axis m, in-plane indices u, u1 along
/// q0 and v, v1 along q1) interpolated with the sample's weights, as bilinear() does.
template <class V>
inline void cell_gradient(const V& voxel, const VrtTable& t, int m, int q0, int q1, int64_t k, int64_t u, int64_t u1,
                          int64_t v, int64_t v1, float wu, float wv, float* g) {
  float c[4][3];
  const int64_t us[2] = {u, u1}, vs[2] = {v, v1};
  for (int j = 0; j < 4; ++j) {
    int64_t idx[3];
    idx[m] = k;
    idx[q0] = us[j & 1];
    idx[q1] = vs[j >> 1];
    voxel_gradient(voxel, t, idx[0], idx[1], idx[2], c[j]);
  }
  for (int a = 0; a < 3; ++a) g[a] = lerp(lerp(c[0][a], c[1][a], wu), lerp(c[2][a], c[3][a], wu), wv);
}

/// cell_gradient for a sample whose stencil lies inside its block and the volume: `q` points at its first voxel,
/// su, sv, sm are the strides along its in-plane axes and its plane axis. The same operations as voxel_gradient and
/// cell_gradient (no clamp applies inside).
inline void interior_cell_gradient(const uint16_t* q, int64_t su, int64_t sv, int64_t sm, const VrtTable& t, int m,
                                   int qu, int qv, float wu, float wv, float* g) {
  const uint16_t* c[4] = {q, q + su, q + sv, q + su + sv};
  float d[3][4];  // [axis][corner]
  for (int j = 0; j < 4; ++j) {
    d[qu][j] = float(int32_t(c[j][su]) - int32_t(c[j][-su])) * t.inv2s[qu];
    d[qv][j] = float(int32_t(c[j][sv]) - int32_t(c[j][-sv])) * t.inv2s[qv];
    d[m][j] = float(int32_t(c[j][sm]) - int32_t(c[j][-sm])) * t.inv2s[m];
  }
  for (int a = 0; a < 3; ++a) g[a] = lerp(lerp(d[a][0], d[a][1], wu), lerp(d[a][2], d[a][3], wu), wv);
}

/// A trilinear sample's gradient: the voxel gradients of its 8 voxels interpolated as trilinear() does (x, y, z).
template <class V>
inline void tri_gradient(const V& voxel, const VrtTable& t, const int64_t* i0, const int64_t* i1, const float* w,
                         float* g) {
  float c[2][2][2][3];
  for (int x = 0; x < 2; ++x)
    for (int y = 0; y < 2; ++y)
      for (int z = 0; z < 2; ++z)
        voxel_gradient(voxel, t, x ? i1[0] : i0[0], y ? i1[1] : i0[1], z ? i1[2] : i0[2], c[x][y][z]);
  for (int a = 0; a < 3; ++a) {
    const float d00 = lerp(c[0][0][0][a], c[1][0][0][a], w[0]), d01 = lerp(c[0][0][1][a], c[1][0][1][a], w[0]);
    const float d10 = lerp(c[0][1][0][a], c[1][1][0][a], w[0]), d11 = lerp(c[0][1][1][a], c[1][1][1][a], w[0]);
    g[a] = lerp(lerp(d00, d10, w[1]), lerp(d01, d11, w[1]), w[2]);
  }
}

/// Composites one sample of raw value `v` into `px` (front to back); `gradient(g)` gives the sample's gradient and
/// is called only for a sample with opacity when the table needs it.
template <class G>
inline void vrt_sample(const VrtTable& t, const VrtRay& ray, uint16_t v, const G& gradient, VrtPixel& px) {
  const float* e = t.entry(v);
  if (!(e[3] > 0.0f)) return;
  float alpha = ray.corrected ? ray.corrected[v - t.lo] : corrected_opacity(e[3], ray.ratio);
  float rgb[3] = {e[0], e[1], e[2]};
  if (t.needs_gradient()) {
    float g[3];
    gradient(g);
    const float len = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    if (!t.gradient_opacity.x.empty()) alpha = alpha * t.gradient_opacity.at(len);
    if (t.shading.on) {
      float d = 1.0f, spec = 0.0f;
      if (len > 0.0f) {
        d = std::fabs(g[0] * ray.light[0] + g[1] * ray.light[1] + g[2] * ray.light[2]) / len;
        d = std::min(d, 1.0f);
        spec = t.shading.specular * specular_power(d, t.shading.power);
      }
      const float f = t.shading.ambient + t.shading.diffuse * d;
      for (float& x : rgb) x = x * f + spec;
    }
    if (!(alpha > 0.0f)) return;
  }
  const float w = (1.0f - px.a) * alpha;
  for (int i = 0; i < 3; ++i) px.c[i] = px.c[i] + w * rgb[i];
  px.a = px.a + w;
  if (px.a >= kTerminationOpacity) px.done = true;
}

MIPCAST_INTERNAL_END
}  // namespace mipcast
