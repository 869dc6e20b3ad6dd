// The volume rendering's scan across rays (vrt_rays_scalar's rule), compiled once per target by Highway: one lane per
// ray, the rays' current samples (bilinear values and their opacities) taken together until one has opacity.
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "src/render/vrt_kernel.cpp"
#include <hwy/foreach_target.h>  // IWYU pragma: keep
#include <hwy/highway.h>

#include "src/render/vrt.hpp"

HWY_BEFORE_NAMESPACE();
namespace mipcast {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

using D32 = hn::CappedTag<uint32_t, kVrtMaxLanes>;

int VrtRaysLanes() { return int(hn::Lanes(D32())); }

uint32_t VrtRays(VrtRaysJob& job) {
  const D32 du;
  const hn::Rebind<int32_t, D32> di;
  const hn::Rebind<float, D32> df;
  constexpr uint32_t kLow = (1u << kVrtShift) - 1u;
  const auto dhu = hn::LoadU(du, job.du_hi), dlu = hn::LoadU(du, job.du_lo);
  const auto dhv = hn::LoadU(du, job.dv_hi), dlv = hn::LoadU(du, job.dv_lo);
  const auto low = hn::Set(du, kLow), frac = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto unit = hn::Set(df, 1.0f / float(1u << kWeightBits));
  const auto half = hn::Set(df, 0.5f);
  const auto low16 = hn::Set(du, 0xFFFFu);
  const auto B = hn::Set(du, uint32_t(job.B));
  const auto su = hn::Set(du, uint32_t(job.su)), sv = hn::Set(du, uint32_t(job.sv));
  const auto dplane = hn::LoadU(di, job.dplane), one = hn::Set(di, 1), lo = hn::Set(di, int32_t(job.lo));
  const int32_t* base = reinterpret_cast<const int32_t*>(job.block);
  auto at = hn::LoadU(di, job.at), left = hn::LoadU(di, job.left);
  auto qu = hn::LoadU(du, job.qu), qv = hn::LoadU(du, job.qv), ru = hn::LoadU(du, job.ru), rv = hn::LoadU(du, job.rv);
  auto parked = hn::FirstN(di, 0);
  auto values = hn::Zero(di);
  for (;;) {
    auto scan = hn::AndNot(parked, hn::Gt(left, hn::Zero(di)));
    if (hn::AllFalse(di, scan)) break;
    const auto lu = hn::ShiftRight<kWeightBits>(qu), lv = hn::ShiftRight<kWeightBits>(qv);
    const auto e = hn::Add(hn::BitCast(du, at), hn::Add(hn::Mul(lu, su), hn::Mul(lv, sv)));
    // Lanes not scanning read the block's first voxel.
    const auto off = hn::IfThenElseZero(scan, hn::BitCast(di, hn::Add(e, e)));  // byte offsets of 16-bit voxels
    const auto eu = hn::IfThenElseZero(hn::Lt(lu, B), su), ev = hn::IfThenElseZero(hn::Lt(lv, B), sv);
    const auto ou = hn::BitCast(di, hn::Add(eu, eu)), ov = hn::BitCast(di, hn::Add(ev, ev));
    auto voxel = [&](hn::Vec<decltype(di)> o) {
      return hn::ConvertTo(df, hn::BitCast(di, hn::And(hn::BitCast(du, hn::GatherOffset(di, base, o)), low16)));
    };
    const auto v00 = voxel(off), v10 = voxel(hn::Add(off, ou)), v01 = voxel(hn::Add(off, ov)),
               v11 = voxel(hn::Add(hn::Add(off, ou), ov));
    const auto wu = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qu, frac))), unit);
    const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qv, frac))), unit);
    const auto a = hn::Add(v00, hn::Mul(hn::Sub(v10, v00), wu));
    const auto b = hn::Add(v01, hn::Mul(hn::Sub(v11, v01), wu));
    const auto s = hn::Add(a, hn::Mul(hn::Sub(b, a), wv));
    const auto v = hn::ConvertTo(di, hn::Add(s, half));
    const auto alpha = hn::GatherIndex(df, job.opacity, hn::IfThenElseZero(scan, hn::Sub(v, lo)));
    const auto hit = hn::And(scan, hn::RebindMask(di, hn::Gt(alpha, hn::Zero(df))));
    parked = hn::Or(parked, hit);
    values = hn::IfThenElse(hit, v, values);
    scan = hn::AndNot(hit, scan);
    if (hn::AllFalse(di, scan) || int32_t(hn::CountTrue(di, parked)) >= job.enough) break;
    // The scanning lanes one step on.
    const auto scan_u = hn::RebindMask(du, scan);
    at = hn::IfThenElse(scan, hn::Add(at, dplane), at);
    left = hn::IfThenElse(scan, hn::Sub(left, one), left);
    const auto tu = hn::Add(ru, dlu), tv = hn::Add(rv, dlv);
    qu = hn::IfThenElse(scan_u, hn::Add(qu, hn::Add(dhu, hn::ShiftRight<kVrtShift>(tu))), qu);
    qv = hn::IfThenElse(scan_u, hn::Add(qv, hn::Add(dhv, hn::ShiftRight<kVrtShift>(tv))), qv);
    ru = hn::IfThenElse(scan_u, hn::And(tu, low), ru), rv = hn::IfThenElse(scan_u, hn::And(tv, low), rv);
  }
  alignas(64) int32_t vals[kVrtMaxLanes];
  hn::StoreU(values, di, vals);
  uint8_t bits[8] = {};
  hn::StoreMaskBits(di, parked, bits);
  const uint32_t out = uint32_t(bits[0]) | (uint32_t(bits[1]) << 8);
  for (int l = 0; l < int(hn::Lanes(di)); ++l)
    if (out >> l & 1u) job.value[l] = uint16_t(vals[l]);
  hn::StoreU(at, di, job.at), hn::StoreU(left, di, job.left);
  hn::StoreU(qu, du, job.qu), hn::StoreU(qv, du, job.qv), hn::StoreU(ru, du, job.ru), hn::StoreU(rv, du, job.rv);
  return out;
}

}  // namespace HWY_NAMESPACE
}  // namespace mipcast
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace mipcast {
HWY_EXPORT(VrtRays);
HWY_EXPORT(VrtRaysLanes);

VrtRaysFn vrt_rays_kernel(size_t target) { return HWY_DISPATCH_TABLE(VrtRays)[target]; }
int vrt_rays_lanes(size_t target) { return HWY_DISPATCH_TABLE(VrtRaysLanes)[target](); }
}  // namespace mipcast
#endif
