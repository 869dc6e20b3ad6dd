// The SIMD sampling kernel, compiled once per target by Highway and dispatched at run time.
// It mirrors cast_scalar (src/render/engine.cpp) and the operations of sampling.hpp one for one.
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "src/render/kernel.cpp"
#include <hwy/foreach_target.h>  // IWYU pragma: keep
#include <hwy/highway.h>

#include "mipcast/geometry.hpp"
#include "src/render/segment.hpp"

HWY_BEFORE_NAMESPACE();
namespace mipcast {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

// Vectorised over the samples of one ray (SIMD over k). Positions stay exact in 32-bit lanes: with
// P = p0 + j d, P >> 8 = (p0 >> 8) + j (d >> 8) + (((p0 & 255) + j (d & 255)) >> 8).
uint16_t CastSimd(const Segment& s) {
  const hn::ScalableTag<uint32_t> du;
  const hn::ScalableTag<int32_t> di;
  const hn::ScalableTag<float> df;
  const int32_t N = int32_t(hn::Lanes(du));
  constexpr int kShift = kFracBits - kWeightBits;  // 8
  const auto iota = hn::Iota(di, 0);
  const auto dhi_u = hn::Set(du, uint32_t(s.d[0] >> kShift)), dlo_u = hn::Set(du, uint32_t(s.d[0] & 255));
  const auto dhi_v = hn::Set(du, uint32_t(s.d[1] >> kShift)), dlo_v = hn::Set(du, uint32_t(s.d[1] & 255));
  const auto frac_mask = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto scale = hn::Set(df, 1.0f / float(1u << kWeightBits));
  const auto half = hn::Set(df, 0.5f);
  const auto su = hn::Set(du, uint32_t(s.su)), sv = hn::Set(du, uint32_t(s.sv)), sm = hn::Set(du, uint32_t(s.sm));
  const auto low16 = hn::Set(du, 0xFFFFu);
  const int32_t* base = reinterpret_cast<const int32_t*>(s.block);
  const bool u_adjacent = s.su == 1;
  const auto off_u = hn::Set(di, 2 * s.su), off_v = hn::Set(di, 2 * s.sv), off_uv = hn::Set(di, 2 * (s.su + s.sv));
  auto best = hn::Zero(di);
  for (int32_t j0 = 0; j0 < s.count; j0 += N) {
    // Lanes past the end repeat the last sample, which leaves the max unchanged.
    const auto j = hn::BitCast(du, hn::Min(iota, hn::Set(di, s.count - 1 - j0)));
    const int64_t pu = s.p0[0] + int64_t(j0) * s.d[0], pv = s.p0[1] + int64_t(j0) * s.d[1];
    const auto qu = hn::Add(hn::Add(hn::Set(du, uint32_t(pu >> kShift)), hn::Mul(j, dhi_u)),
                            hn::ShiftRight<kShift>(hn::Add(hn::Set(du, uint32_t(pu & 255)), hn::Mul(j, dlo_u))));
    const auto qv = hn::Add(hn::Add(hn::Set(du, uint32_t(pv >> kShift)), hn::Mul(j, dhi_v)),
                            hn::ShiftRight<kShift>(hn::Add(hn::Set(du, uint32_t(pv & 255)), hn::Mul(j, dlo_v))));
    const auto iu = hn::ShiftRight<kWeightBits>(qu), iv = hn::ShiftRight<kWeightBits>(qv);
    const auto k = hn::Add(hn::Set(du, uint32_t(s.k0 + j0)), j);
    const auto addr = hn::Add(hn::Add(hn::Mul(iu, su), hn::Mul(iv, sv)), hn::Mul(k, sm));
    const auto off = hn::BitCast(di, hn::Add(addr, addr));  // byte offsets of 16-bit voxels
    const auto w0 = hn::BitCast(du, hn::GatherOffset(di, base, off));
    const auto w1 = hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_v)));
    hn::Vec<decltype(du)> v00, v10, v01, v11;
    if (u_adjacent) {  // one 32-bit load holds both neighbours along u
      v00 = hn::And(w0, low16);
      v10 = hn::ShiftRight<16>(w0);
      v01 = hn::And(w1, low16);
      v11 = hn::ShiftRight<16>(w1);
    } else {
      v00 = hn::And(w0, low16);
      v01 = hn::And(w1, low16);
      v10 = hn::And(hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_u))), low16);
      v11 = hn::And(hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_uv))), low16);
    }
    const auto wu = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qu, frac_mask))), scale);
    const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qv, frac_mask))), scale);
    const auto f00 = hn::ConvertTo(df, hn::BitCast(di, v00)), f10 = hn::ConvertTo(df, hn::BitCast(di, v10));
    const auto f01 = hn::ConvertTo(df, hn::BitCast(di, v01)), f11 = hn::ConvertTo(df, hn::BitCast(di, v11));
    const auto a = hn::Add(f00, hn::Mul(hn::Sub(f10, f00), wu));
    const auto b = hn::Add(f01, hn::Mul(hn::Sub(f11, f01), wu));
    const auto smp = hn::Add(a, hn::Mul(hn::Sub(b, a), wv));
    best = hn::Max(best, hn::ConvertTo(di, hn::Add(smp, half)));
  }
  return uint16_t(hn::GetLane(hn::MaxOfLanes(di, best)));
}

const char* TargetName() { return hwy::TargetName(HWY_TARGET); }

}  // namespace HWY_NAMESPACE
}  // namespace mipcast
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace mipcast {
HWY_EXPORT(CastSimd);
HWY_EXPORT(TargetName);

uint16_t cast_simd(const Segment& s) { return HWY_DYNAMIC_DISPATCH(CastSimd)(s); }
std::string simd_target_name() { return HWY_DYNAMIC_DISPATCH(TargetName)(); }
}  // namespace mipcast
#endif
