#pragma once
// The depth-enhanced projections' ray operators (docs/geometry.md, "Depth-enhanced projections"; ordered_walk.hpp):
// the definitions, taken by the reference and the engine alike.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "mipcast/enhanced.hpp"
#include "mipcast/export.hpp"
#include "src/render/ordered_walk.hpp"
#include "src/render/vrt.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Throws Error naming "mode" unless the view is a MIP's (what the depth-enhanced projections sample).
void check_mip_view(const ViewSetup& view, const char* what);

/// What the rays of one depth-shaded MIP share.
struct DmipContext {
  explicit DmipContext(const ViewSetup& v) : distance(v), diameter(2.0 * distance.radius()) {}
  ViewerDistance distance;
  double diameter;
  double strength = 0;
  uint16_t base = 0;  // the volume's smallest raw value
  uint16_t weighted(uint16_t v, double w) const {
    return uint16_t(base + uint16_t(std::floor(double(v - base) * w + 0.5)));
  }
};

struct DmipRay {
  const DmipContext* ctx = nullptr;
  bool any = false;
  uint16_t best = 0;
  uint16_t floor = 0;    // a bound the pixel reaches (the engine's: its MIP sample weighted as the farthest can be)
  uint16_t top = 65535;  // a bound of the ray's values (the engine's: its MIP pixel)
  uint8_t unmeasured = 0;
  double depth = 0;
  double behind = -1e300;  // less than the distance of every sample still to come (the last one measured's)
  /// Whether samples at `top` at least `mm` from the viewer (less 0.001 for rounding) would weigh more than `best`.
  bool can_rise(double mm) const {
    return ctx->weighted(top, cue_weight(mm - 1e-3, ctx->diameter, ctx->strength)) > best;
  }
  bool take(const OrderedSample& s) {
    // A weighted value is at most the value: a sample at most `best`, or below `floor`, cannot give the pixel. Every
    // 16th such sample is measured all the same, to end the ray once nothing behind can rise above `best`.
    if ((any && s.value <= best) || s.value < floor) {
      if (!any || ++unmeasured < 16) return true;
      unmeasured = 0;
      behind = s.distance(ctx->distance);
      return can_rise(behind);
    }
    const double d = s.distance(ctx->distance);
    behind = d;
    const uint16_t w = ctx->weighted(s.value, cue_weight(d, ctx->diameter, ctx->strength));
    if (!any || w > best) {
      any = true;
      best = w;
      depth = d;
    }
    return can_rise(d);  // the samples behind lie farther, so weigh less
  }
  bool passes(const WalkBlock& b) const {
    const uint16_t v = std::min(b.max, top);
    if (v < floor) return true;
    if (!any && floor == 0) return false;
    // The ray's samples in a later block lie behind those it has taken.
    const uint16_t bound = ctx->weighted(v, cue_weight(std::max(b.near, behind - 1e-3), ctx->diameter, ctx->strength));
    return any ? bound <= best : bound < floor;
  }
};

/// The smallest raw value whose physical value is at least p.threshold (65536: none); throws Error naming
/// "threshold".
int32_t lmip_raw_threshold(const LmipParams& p, const VolumeInfo& info);

/// What the rays of one local MIP share.
struct LmipContext {
  int32_t threshold = 0;  // raw: the smallest raw value at or above the threshold (65536: none)
};

struct LmipRay {
  const LmipContext* ctx = nullptr;
  bool climbing = false, any = false;
  uint16_t best = 0;  // the ray's maximum while it does not climb, then the climb's value
  int64_t last = 0;   // the climb's last sample
  OrderedSample at;   // the sample that gave `best`
  bool take(const OrderedSample& s) {
    if (climbing) {
      if (s.seq != last + 1 || s.value < best) return false;  // samples passed over lie below the threshold
      last = s.seq;
      if (s.value > best) best = s.value, at = s;
      return true;
    }
    if (!any || s.value > best) best = s.value, at = s;
    any = true;
    if (int32_t(s.value) >= ctx->threshold) {
      climbing = true;
      best = s.value, at = s, last = s.seq;
    }
    return true;
  }
  bool passes(const WalkBlock& b) const { return int32_t(b.max) < ctx->threshold; }
};

/// What the rays of one MIDA share: the transfer function's table (volume_rendering's, without shading), the
/// normalised value of each raw value, and gamma.
struct MidaContext {
  VrtTable t;
  std::vector<float> norm;  // [raw - t.lo]
  float gamma = 0, k = 1;   // delta scales by k = 1 + min(gamma, 0)
  float normalised(uint16_t v) const { return norm[size_t(std::clamp(v, t.lo, t.hi) - t.lo)]; }
};
MidaContext make_mida_context(const MidaParams& p, const VolumeInfo& info);

struct MidaRay {
  const MidaContext* ctx = nullptr;
  VrtRay vr;
  float c[3] = {0, 0, 0};
  float a = 0;
  float smax = 0;     // the running maximum of normalised values
  uint16_t top = 0;   // the ray's MIP pixel: its largest sample (the volume's smallest value when it has none)
  float top_n = 1;    // its normalised value: once smax reaches it, delta stays 0
  bool half = false;  // the opacity has reached 1/2, first at sample `at` (the pixel's depth)
  OrderedSample at;
  void set_top(uint16_t v) {
    top = std::clamp(v, ctx->t.lo, ctx->t.hi);
    top_n = ctx->normalised(top);
  }
  bool take(const OrderedSample& s) {
    const MidaContext& x = *ctx;
    const uint16_t v = std::clamp(s.value, x.t.lo, x.t.hi);
    const float n = x.normalised(v);
    float delta = 0.0f;
    if (n > smax) {
      delta = n - smax;
      smax = n;
    }
    const float beta = 1.0f - delta * x.k;
    const float* e = x.t.entry(v);
    const float alpha = e[3] > 0.0f ? corrected_opacity(e[3], vr.ratio) : 0.0f;
    const float keep = beta * a;
    const float w = (1.0f - keep) * alpha;
    for (int i = 0; i < 3; ++i) c[i] = beta * c[i] + w * e[i];
    a = keep + w;
    if (!half && a >= 0.5f) half = true, at = s;
    // Nothing behind changes the ray once it is opaque enough and its running maximum is the ray's (or delta counts
    // for nothing).
    return !(a >= kTerminationOpacity && (x.k == 0.0f || smax >= top_n));
  }
  bool passes(const WalkBlock& b) const {
    const MidaContext& x = *ctx;
    const uint16_t hi = std::clamp(b.max, x.t.lo, x.t.hi), lo = std::clamp(b.min, x.t.lo, x.t.hi);
    return !x.t.any_opaque(b.min, b.max) && std::max(x.normalised(lo), x.normalised(hi)) <= smax;
  }
  /// The pixel: premultiplied red, green, blue and opacity.
  void result(float* o) const {
    const MidaContext& x = *ctx;
    float r[4] = {c[0], c[1], c[2], a};
    if (x.gamma > 0.0f) {
      const float* e = x.t.entry(top);
      const float m[4] = {e[0] * e[3], e[1] * e[3], e[2] * e[3], e[3]};
      for (int i = 0; i < 4; ++i) r[i] = (1.0f - x.gamma) * r[i] + x.gamma * m[i];
    }
    for (int i = 0; i < 4; ++i) o[i] = r[i];
  }
};

/// The largest sample of a ray (the reference's MIP pixel).
struct MaxRay {
  bool any = false;
  uint16_t top = 0;
  bool take(const OrderedSample& s) {
    if (!any || s.value > top) top = s.value;
    any = true;
    return true;
  }
};

MIPCAST_INTERNAL_END
}  // namespace mipcast
