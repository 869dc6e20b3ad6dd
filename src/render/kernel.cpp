// The SIMD sampling kernel, compiled once per target by Highway and dispatched at run time.
// It mirrors cast_scalar (src/render/segment.hpp) and the operations of sampling.hpp one for one, for each
// reduction of the projection operator (src/render/reducer.hpp).
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "src/render/kernel.cpp"
#include <hwy/foreach_target.h>  // IWYU pragma: keep
#include <hwy/highway.h>

#include <algorithm>
#include <climits>
#include <cstring>
#include <type_traits>
#include <vector>

#include "mipcast/error.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/row_pairs-inl.h"
#include "src/render/segment.hpp"

HWY_BEFORE_NAMESPACE();
namespace mipcast {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

// The steps of sampling.hpp's bilinear, on vectors, with the same operations in the same order (no fused
// multiply-add): a + (b - a) * w.
template <class V>
V Lerp(V a, V b, V w) {
  return hn::Add(a, hn::Mul(hn::Sub(b, a), w));
}

// N consecutive 16-bit voxels as floats (exact).
template <class DF>
hn::Vec<DF> LoadVoxels(DF df, const uint16_t* p) {
  const hn::RebindToSigned<DF> di;
  const hn::RebindToUnsigned<DF> du;
  const hn::Rebind<uint16_t, decltype(du)> d16;
  return hn::ConvertTo(df, hn::BitCast(di, hn::PromoteTo(du, hn::LoadU(d16, p))));
}

// The rounding of sampling.hpp's bilinear: int(s + 0.5f), per lane.
template <class DF>
hn::Vec<hn::RebindToSigned<DF>> Round(DF df, hn::Vec<DF> s) {
  const hn::RebindToSigned<DF> di;
  return hn::ConvertTo(di, hn::Add(s, hn::Set(df, 0.5f)));
}

// Max and Min reduce unrounded samples and round once: int(s + 0.5f) is monotone in s, so rounding the
// largest (smallest) sample gives the largest (smallest) rounded sample, bit for bit, at one conversion per
// ray or row group instead of one per vector. Sum rounds every sample (Accumulate).
template <Op kOp, class DF>
hn::Vec<DF> Start(DF df) {
  return kOp == Op::Max ? hn::Zero(df) : hn::Set(df, 65535.0f);
}
template <Op kOp, class V>
V Combine(V a, V b) {
  if constexpr (kOp == Op::Max)
    return hn::Max(a, b);
  else
    return hn::Min(a, b);
}
template <Op kOp, class DF>
uint16_t Rounded(DF df, hn::Vec<DF> best) {
  const hn::RebindToSigned<DF> di;
  if constexpr (kOp == Op::Max)
    return uint16_t(hn::GetLane(hn::MaxOfLanes(di, Round(df, best))));
  else
    return uint16_t(hn::GetLane(hn::MinOfLanes(di, Round(df, best))));
}

// What a ray kernel returns: the reduced sample (Max, Min) or the sum of the rounded samples (Sum).
template <Op kOp>
using RayResult = std::conditional_t<kOp == Op::Sum, uint32_t, uint16_t>;

// Per-lane state of a ray kernel: unrounded best samples (Max, Min) or integer sums (Sum).
template <Op kOp, class DF>
struct RayAcc {
  hn::Vec<DF> best;
  hn::Vec<hn::RebindToSigned<DF>> sum;
  explicit RayAcc(DF df) : best(Start<(kOp == Op::Sum ? Op::Max : kOp)>(df)), sum(hn::Zero(hn::RebindToSigned<DF>())) {}
  // Takes samples s of the lanes in `valid` (Sum; Max and Min take every lane, whose extra lanes repeat a
  // sample of the run).
  void Take(DF df, hn::Vec<DF> s, hn::Mask<hn::RebindToSigned<DF>> valid) {
    if constexpr (kOp == Op::Sum)
      sum = hn::Add(sum, hn::IfThenElseZero(valid, Round(df, s)));
    else
      best = Combine<kOp>(best, s);
  }
  RayResult<kOp> Result(DF df) const {
    if constexpr (kOp == Op::Sum) {
      const hn::RebindToSigned<DF> di;
      return uint32_t(hn::GetLane(hn::SumOfLanes(di, sum)));
    } else {
      return Rounded<kOp>(df, best);
    }
  }
};

// Which neighbours one 32-bit gather brings at once: both along u (u stride 1), both along v (v stride 1:
// z lines are contiguous), or neither (four gathers).
enum class Pairs { U, V, None };

// Vectorised over the samples of one ray (SIMD over k). Positions stay exact in 32-bit lanes: with
// P = p0 + j d, P >> 8 = (p0 >> 8) + j (d >> 8) + (((p0 & 255) + j (d & 255)) >> 8).
template <Pairs kPairs, Op kOp>
RayResult<kOp> CastRay(const Segment& s) {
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
  const auto su = hn::Set(du, uint32_t(s.su)), sv = hn::Set(du, uint32_t(s.sv)), sm = hn::Set(du, uint32_t(s.sm));
  const auto low16 = hn::Set(du, 0xFFFFu);
  const int32_t* base = reinterpret_cast<const int32_t*>(s.block);
  const auto off_u = hn::Set(di, 2 * s.su), off_v = hn::Set(di, 2 * s.sv), off_uv = hn::Set(di, 2 * (s.su + s.sv));
  RayAcc<kOp, decltype(df)> acc(df);
  for (int32_t j0 = 0; j0 < s.count; j0 += N) {
    // Lanes past the end repeat the last sample, which leaves a max or min unchanged (a sum masks them).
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
    hn::Vec<decltype(du)> v00, v10, v01, v11;
    if constexpr (kPairs == Pairs::U) {
      const auto w1 = hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_v)));
      v00 = hn::And(w0, low16);
      v10 = hn::ShiftRight<16>(w0);
      v01 = hn::And(w1, low16);
      v11 = hn::ShiftRight<16>(w1);
    } else if constexpr (kPairs == Pairs::V) {
      const auto w1 = hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_u)));
      v00 = hn::And(w0, low16);
      v01 = hn::ShiftRight<16>(w0);
      v10 = hn::And(w1, low16);
      v11 = hn::ShiftRight<16>(w1);
    } else {
      v00 = hn::And(w0, low16);
      v01 = hn::And(hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_v))), low16);
      v10 = hn::And(hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_u))), low16);
      v11 = hn::And(hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_uv))), low16);
    }
    const auto wu = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qu, frac_mask))), scale);
    const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qv, frac_mask))), scale);
    const auto f00 = hn::ConvertTo(df, hn::BitCast(di, v00)), f10 = hn::ConvertTo(df, hn::BitCast(di, v10));
    const auto f01 = hn::ConvertTo(df, hn::BitCast(di, v01)), f11 = hn::ConvertTo(df, hn::BitCast(di, v11));
    acc.Take(df, Lerp(Lerp(f00, f10, wu), Lerp(f01, f11, wu), wv), hn::FirstN(di, size_t(s.count - j0)));
  }
  return acc.Result(df);
}

// A ray that keeps its in-plane position (views along an axis, e.g. from above) on planes one element apart
// (plane axis z): the four neighbour lines are contiguous, so plain loads and two constant weights.
template <Op kOp>
RayResult<kOp> CastStraight(const Segment& s) {
  const hn::ScalableTag<float> df;
  const hn::ScalableTag<int32_t> di;
  const int32_t N = int32_t(hn::Lanes(df));
  const uint16_t* p00 = s.block + (s.p0[0] >> kFracBits) * s.su + (s.p0[1] >> kFracBits) * s.sv + s.k0;
  const uint16_t *p10 = p00 + s.su, *p01 = p00 + s.sv, *p11 = p00 + s.su + s.sv;
  const float fu = weight_of(s.p0[0]), fv = weight_of(s.p0[1]);
  auto scalar = [&](int32_t from) {  // samples from..count-1, as sampling.hpp defines them
    RayResult<kOp> r = kOp == Op::Min ? 65535 : 0;
    for (int32_t j = from; j < s.count; ++j) {
      const uint16_t v = bilinear(p00[j], p10[j], p01[j], p11[j], fu, fv);
      if constexpr (kOp == Op::Max)
        r = std::max<RayResult<kOp>>(r, v);
      else if constexpr (kOp == Op::Min)
        r = std::min<RayResult<kOp>>(r, v);
      else
        r += v;
    }
    return r;
  };
  if (s.count < N) return scalar(0);
  const auto wu = hn::Set(df, fu), wv = hn::Set(df, fv);
  RayAcc<kOp, decltype(df)> acc(df);
  const auto all = hn::FirstN(di, size_t(N));
  int32_t j0 = 0;
  for (; j0 + N <= s.count; j0 += N) {
    const auto f00 = LoadVoxels(df, p00 + j0), f10 = LoadVoxels(df, p10 + j0);
    const auto f01 = LoadVoxels(df, p01 + j0), f11 = LoadVoxels(df, p11 + j0);
    acc.Take(df, Lerp(Lerp(f00, f10, wu), Lerp(f01, f11, wu), wv), all);
  }
  if (j0 == s.count) return acc.Result(df);
  if constexpr (kOp == Op::Sum) {
    return acc.Result(df) + scalar(j0);
  } else {
    // The last vector overlaps the one before: a max or min does not mind.
    j0 = s.count - N;
    const auto f00 = LoadVoxels(df, p00 + j0), f10 = LoadVoxels(df, p10 + j0);
    const auto f01 = LoadVoxels(df, p01 + j0), f11 = LoadVoxels(df, p11 + j0);
    acc.Take(df, Lerp(Lerp(f00, f10, wu), Lerp(f01, f11, wu), wv), all);
    return acc.Result(df);
  }
}

template <Op kOp>
RayResult<kOp> CastSimdT(const Segment& s) {
  if (s.d[0] == 0 && s.d[1] == 0 && s.sm == 1) return CastStraight<kOp>(s);
  if (s.su == 1) return CastRay<Pairs::U, kOp>(s);
  if (s.sv == 1) return CastRay<Pairs::V, kOp>(s);
  return CastRay<Pairs::None, kOp>(s);
}

// Trilinear samples (see TriSegment), vectorised over the samples of one ray: per sample four 32-bit gathers, each
// bringing a voxel and its z neighbour (z lines are contiguous), then sampling.hpp's trilinear: along x, y, z.
template <Op kOp>
RayResult<kOp> CastTriT(const TriSegment& s) {
  const hn::ScalableTag<uint32_t> du;
  const hn::ScalableTag<int32_t> di;
  const hn::ScalableTag<float> df;
  const int64_t N = int64_t(hn::Lanes(du));
  constexpr int kShift = kFracBits - kWeightBits;  // 8
  const auto iota = hn::Iota(di, 0);
  hn::Vec<decltype(du)> dhi[3], dlo[3];
  for (int a = 0; a < 3; ++a) {
    dhi[a] = hn::Set(du, uint32_t(s.d[a] >> kShift));
    dlo[a] = hn::Set(du, uint32_t(s.d[a] & 255));
  }
  const auto frac_mask = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto scale = hn::Set(df, 1.0f / float(1u << kWeightBits));
  const auto sx = hn::Set(du, uint32_t(s.sx)), sy = hn::Set(du, uint32_t(s.sy));
  const auto low16 = hn::Set(du, 0xFFFFu);
  const int32_t* base = reinterpret_cast<const int32_t*>(s.block);
  const auto off_x = hn::Set(di, 2 * s.sx), off_y = hn::Set(di, 2 * s.sy), off_xy = hn::Set(di, 2 * (s.sx + s.sy));
  RayAcc<kOp, decltype(df)> acc(df);
  for (int64_t j0 = 0; j0 < s.count; j0 += N) {
    // Lanes past the end repeat the last sample, which leaves a max or min unchanged (a sum masks them).
    const auto j = hn::BitCast(du, hn::Min(iota, hn::Set(di, int32_t(std::min<int64_t>(s.count - 1 - j0, N)))));
    hn::Vec<decltype(du)> q[3];
    for (int a = 0; a < 3; ++a) {
      const int64_t p = s.p0[a] + j0 * s.d[a];
      q[a] = hn::Add(hn::Add(hn::Set(du, uint32_t(p >> kShift)), hn::Mul(j, dhi[a])),
                     hn::ShiftRight<kShift>(hn::Add(hn::Set(du, uint32_t(p & 255)), hn::Mul(j, dlo[a]))));
    }
    const auto addr =
        hn::Add(hn::Add(hn::Mul(hn::ShiftRight<kWeightBits>(q[0]), sx), hn::Mul(hn::ShiftRight<kWeightBits>(q[1]), sy)),
                hn::ShiftRight<kWeightBits>(q[2]));
    const auto off = hn::BitCast(di, hn::Add(addr, addr));  // byte offsets of 16-bit voxels
    const auto g00 = hn::BitCast(du, hn::GatherOffset(di, base, off));
    const auto g01 = hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_y)));
    const auto g10 = hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_x)));
    const auto g11 = hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, off_xy)));
    auto weight = [&](hn::Vec<decltype(du)> qa) {
      return hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qa, frac_mask))), scale);
    };
    const auto wx = weight(q[0]), wy = weight(q[1]), wz = weight(q[2]);
    auto lo = [&](hn::Vec<decltype(du)> g) { return hn::ConvertTo(df, hn::BitCast(di, hn::And(g, low16))); };
    auto hi = [&](hn::Vec<decltype(du)> g) { return hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(g))); };
    const auto d0 = Lerp(Lerp(lo(g00), lo(g10), wx), Lerp(lo(g01), lo(g11), wx), wy);  // z
    const auto d1 = Lerp(Lerp(hi(g00), hi(g10), wx), Lerp(hi(g01), hi(g11), wx), wy);  // z + 1
    acc.Take(df, Lerp(d0, d1, wz), hn::FirstN(di, size_t(std::min<int64_t>(s.count - j0, N))));
  }
  return acc.Result(df);
}

// Each lane's two z neighbours, window indices t and t + 1 (in 0..2N-1), from the window A0 (z values 0..N-1)
// and A1 (N..2N-1): one two-table permute each on AVX-512, two lookups and a select elsewhere (their indices and
// masks made once, where t stays the same over planes).
template <class DF>
struct Neighbours {
  using VI = hn::Vec<hn::RebindToSigned<DF>>;
  VI t, t1;
#if !(HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL)
  using Idx = decltype(hn::IndicesFromVec(DF(), hn::Zero(hn::RebindToSigned<DF>())));
  Idx ia, ib;
  hn::Mask<DF> sa, sb;
#endif
  Neighbours(DF df, VI t_, VI t1_) : t(t_), t1(t1_) {
#if !(HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL)
    const hn::RebindToSigned<DF> di;
    const int32_t N = int32_t(hn::Lanes(df));
    const auto lane_mask = hn::Set(di, N - 1);
    ia = hn::IndicesFromVec(df, hn::And(t, lane_mask));
    ib = hn::IndicesFromVec(df, hn::And(t1, lane_mask));
    sa = hn::RebindMask(df, hn::Lt(t, hn::Set(di, N)));
    sb = hn::RebindMask(df, hn::Lt(t1, hn::Set(di, N)));
#else
    (void)df;
#endif
  }
  void Pick(hn::Vec<DF> A0, hn::Vec<DF> A1, hn::Vec<DF>& a, hn::Vec<DF>& b) const {
#if HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL
    a = hn::Vec<DF>{_mm512_permutex2var_ps(A0.raw, t.raw, A1.raw)};
    b = hn::Vec<DF>{_mm512_permutex2var_ps(A0.raw, t1.raw, A1.raw)};
#else
    a = hn::IfThenElse(sa, hn::TableLookupLanes(A0, ia), hn::TableLookupLanes(A1, ia));
    b = hn::IfThenElse(sb, hn::TableLookupLanes(A0, ib), hn::TableLookupLanes(A1, ib));
#endif
  }
};

// The window of plane k at u position pu: the two z lines at u = iu and iu + 1 from z = zmin, 2N values each,
// interpolated along u with the plane's one weight (the first step of sampling.hpp's bilinear): A0 holds z
// values zmin..zmin+N-1, A1 the next N.
template <class DF, class Job>
void LoadWindow(DF df, const Job& j, int64_t pu, int32_t k, int32_t zmin, hn::Vec<DF>& A0, hn::Vec<DF>& A1) {
  const size_t N = hn::Lanes(df);
  const auto wu = hn::Set(df, weight_of(pu));
  const uint16_t* l0 = j.block + (pu >> kFracBits) * j.su + int64_t(j.k0 + k) * j.sm + zmin;
  const uint16_t* l1 = l0 + j.su;
  A0 = Lerp(LoadVoxels(df, l0), LoadVoxels(df, l1), wu);
  A1 = Lerp(LoadVoxels(df, l0 + N), LoadVoxels(df, l1 + N), wu);
}

// Gives rows 0..n-1 of `pixels` their lanes' results: the rounded best samples (Max, Min), or sums and counts.
template <class R, class DF>
void StoreGroup(DF df, typename R::Acc* pixels, int32_t n, hn::Vec<DF> best, hn::Vec<hn::RebindToSigned<DF>> sum,
                hn::Vec<hn::RebindToSigned<DF>> cnt) {
  const hn::RebindToSigned<DF> di;
  HWY_ALIGN int32_t out[hn::MaxLanes(di)];
  if constexpr (R::kOp == Op::Sum) {
    HWY_ALIGN int32_t counts[hn::MaxLanes(di)];
    hn::Store(sum, di, out);
    hn::Store(cnt, di, counts);
    for (int32_t l = 0; l < n; ++l) {
      pixels[l].sum += uint32_t(out[l]);
      pixels[l].count += uint32_t(counts[l]);
    }
  } else {
    (void)sum;
    (void)cnt;
    hn::Store(Round(df, best), di, out);
    for (int32_t l = 0; l < n; ++l) R::merge(pixels[l], uint16_t(out[l]));
  }
}

// SIMD across the rows of an image column (see ColumnJob). Per plane: the two z lines at u = iu and iu + 1
// are loaded contiguously over a window of 2N z values and interpolated along u with the plane's single
// weight (the first step of sampling.hpp's bilinear); each row then picks its two z neighbours from the
// window with lane permutes and interpolates along z.
template <class R>
void CastColumnT(const ColumnJobT<typename R::Acc>& j) {
  constexpr Op kOp = R::kOp;
  constexpr Op kBestOp = kOp == Op::Sum ? Op::Max : kOp;  // the unrounded best sample's start (unused for Sum)
  const hn::ScalableTag<float> df;
  const hn::ScalableTag<int32_t> di;
  const int32_t N = int32_t(hn::Lanes(df));
  HWY_ALIGN int32_t lane_iv[hn::MaxLanes(di)];
  HWY_ALIGN float lane_wv[hn::MaxLanes(df)];
  // The next block's share of cache lines, a few per plane.
  const int32_t groups = (j.rows + N - 1) / N;
  const size_t pf_per_plane = j.prefetch ? size_t(j.prefetch_lines / std::max(1, groups * j.count) + 1) : 0;
  for (int32_t r0 = 0; r0 < j.rows; r0 += N) {
    const int32_t n = std::min(N, j.rows - r0);
    int32_t zmin = INT32_MAX, zmax = INT32_MIN;
    bool may_change = !R::kSkips || !j.skip;
    for (int32_t l = 0; l < N; ++l) {  // lanes past the end repeat the last row
      const int32_t r = r0 + std::min(l, n - 1);
      lane_iv[l] = j.iv[r];
      lane_wv[l] = j.wv[r];
      zmin = std::min(zmin, j.iv[r]);
      zmax = std::max(zmax, j.iv[r]);
      if constexpr (R::kSkips) may_change = may_change || R::may_change(j.bound, j.pixels[r]);
    }
    if (!may_change) continue;
    if (zmax + 1 - zmin >= 2 * N) {  // rows too far apart in z for one window: plain loop
      ColumnJobT<typename R::Acc> part = j;
      part.rows = n;
      part.iv = j.iv + r0;
      part.wv = j.wv + r0;
      part.pixels = j.pixels + r0;
      cast_column_scalar<R>(part);
      continue;
    }
    const auto t = hn::Sub(hn::Load(di, lane_iv), hn::Set(di, zmin));
    const auto t1 = hn::Add(t, hn::Set(di, 1));
    const Neighbours<decltype(df)> pick(df, t, t1);
    const auto wv = hn::Load(df, lane_wv);
    auto best = Start<kBestOp>(df);  // Max, Min: unrounded, rounded per row below
    auto sum = hn::Zero(di);         // Sum: rounded samples
    int64_t pu = j.pu;
    if (zmax + 1 - zmin < N) {  // rows close enough in z for a window of one vector
      const auto ia = hn::IndicesFromVec(df, t), ib = hn::IndicesFromVec(df, t1);
      for (int32_t k = 0; k < j.count; ++k, pu += j.du) {
        if (pf_per_plane) j.prefetch->step(pf_per_plane);
        const uint16_t* l0 = j.block + (pu >> kFracBits) * j.su + int64_t(j.k0 + k) * j.sm + zmin;
        const auto A0 = Lerp(LoadVoxels(df, l0), LoadVoxels(df, l0 + j.su), hn::Set(df, weight_of(pu)));
        const auto a = hn::TableLookupLanes(A0, ia), b = hn::TableLookupLanes(A0, ib);
        if constexpr (kOp == Op::Sum)
          sum = hn::Add(sum, Round(df, Lerp(a, b, wv)));
        else
          best = Combine<kOp>(best, Lerp(a, b, wv));
      }
      StoreGroup<R>(df, j.pixels + r0, n, best, sum, hn::Set(di, j.count));
      continue;
    }
    for (int32_t k = 0; k < j.count; ++k, pu += j.du) {
      if (pf_per_plane) j.prefetch->step(pf_per_plane);
      hn::Vec<decltype(df)> A0, A1;
      LoadWindow(df, j, pu, k, zmin, A0, A1);
      hn::Vec<decltype(df)> a, b;
      pick.Pick(A0, A1, a, b);
      if constexpr (kOp == Op::Sum)
        sum = hn::Add(sum, Round(df, Lerp(a, b, wv)));
      else
        best = Combine<kOp>(best, Lerp(a, b, wv));
    }
    StoreGroup<R>(df, j.pixels + r0, n, best, sum, hn::Set(di, j.count));
  }
}

// The window a group's rows pick their z neighbours from: 2N floats of each of the plane's two z lines.
int32_t ColumnLanes() { return int32_t(hn::Lanes(hn::ScalableTag<float>())); }

// Whether n rows dv_row apart fit the window (of `vectors` vectors of z values) on every plane: z indices floor(P /
// 2^32) of two positions D apart differ by at most (D >> 32) + 1, and a row also reads its z + 1 neighbour.
bool TiltGroupFits(int64_t n, int64_t dv_row, int32_t N, int32_t vectors = 2) {
  const int64_t span = (n - 1) * (dv_row < 0 ? -dv_row : dv_row);
  return (span >> kFracBits) + 2 < vectors * int64_t(N);
}

int32_t RowsPerTiltGroup(int64_t dv_row) {
  const int32_t N = ColumnLanes();
  int32_t n = 1;
  while (n < N && TiltGroupFits(n + 1, dv_row, N)) ++n;
  return n;
}

// The window of a tilted column job's plane k (LoadWindow's): per plane its first z line and its u weight.
struct TiltWindow {
  const uint16_t* const* lines;
  const float* weights;
  ptrdiff_t su;
};

// SIMD across the rows of a tilted image column (TiltJobT, or TriColumnJobT: its samples for planes). As CastColumn,
// except that the rows' z positions move from plane to plane: per plane each lane's z position (P >> 8, exact in 32
// bits: P0 >> 8 + j (d >> 8) + ((P0 & 255) + j (d & 255)) >> 8), its z index, weight and lane permute are
// recomputed, the window starts at the z of the group's first row on that plane (its last when z falls down the
// column), or at 0 when that row is above the block, and lanes whose row has no sample on the plane are masked out.
// window(df, k, zmin, A0, A1) loads plane k's window from z = zmin (0 <= zmin <= the block's last z), or, for a
// TiltWindow, the kernel loads it from the window's lines.
// kLaneBounds (TiltJobT::lane_bounds): which lanes have a sample on a plane is tested on their positions, and the
// samples are counted, instead of taken from the job's row intervals.
// kNarrow (TiltWindow only): the group's rows span fewer z values than a vector has lanes, so the window is one
// vector of each z line and the z neighbours come from single-table permutes.
template <class R, bool kLaneBounds, bool kNarrow, class Job, class Window>
void CastTiltRows(const Job& j, const Window& window) {
  constexpr Op kOp = R::kOp;
  constexpr Op kBestOp = kOp == Op::Sum ? Op::Max : kOp;
  const hn::ScalableTag<float> df;
  const hn::ScalableTag<int32_t> di;
  const hn::ScalableTag<uint32_t> du;
  const int32_t N = int32_t(hn::Lanes(df));
  // Local copies: the prefetcher's stores would otherwise make the compiler reload the job's fields every plane.
  const int32_t rows = j.rows, count = j.count, group = j.group;
  const int64_t pv = j.pv, dv_row = j.dv_row, dv_plane = j.dv_plane;
  const int32_t* const plane_ra = j.ra;
  const int32_t* const plane_rb = j.rb;
  // The prefetcher's state in a local too (copied back at the end), and a tilted job's window data.
  Prefetcher prefetch = j.prefetch ? *j.prefetch : Prefetcher();
  const uint16_t* const* lines = nullptr;
  const float* weights = nullptr;
  ptrdiff_t su = 0;
  if constexpr (std::is_same_v<Window, TiltWindow>) lines = window.lines, weights = window.weights, su = window.su;
  const int32_t groups = (rows + group - 1) / group;
  const size_t pf_per_plane = j.prefetch ? size_t(j.prefetch_lines / std::max(1, groups * count) + 1) : 0;
  const auto iota = hn::Iota(di, 0);
  const auto dhi = hn::Set(du, uint32_t(dv_plane >> 8)), dlo = hn::Set(du, uint32_t(dv_plane & 255));
  const auto frac_mask = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto scale = hn::Set(df, 1.0f / float(1u << kWeightBits));
  // Lane l's row offset r dv_row (r = r0 + l) as r (dv_row >> 8) + ((r (dv_row & 255)) >> 8) above the low 8 bits
  // ((r (dv_row & 255)) & 255), modulo 2^32 (exact where it matters: lanes whose positions fit 32 bits).
  const auto row_hi = hn::Set(du, uint32_t(uint64_t(dv_row) >> 8)), row_lo = hn::Set(du, uint32_t(dv_row & 255));
  const auto low8 = hn::Set(du, 255u);
  const auto pv_hi = hn::Set(du, uint32_t(pv >> 8)), pv_lo = hn::Set(du, uint32_t(pv & 255));
  // Lane bounds: lo <= P <= hi exactly when (P >> 8) - lo8 <= hi8 - lo8 (unsigned) if hi's low 8 bits are all 1, else
  // when (P >> 8) - lo8 < hi8 - lo8 or P >> 8 == hi8 with P & 255 <= hi_low.
  uint32_t lo8 = 0, hi8 = 0, hi_low = 255;
  if constexpr (kLaneBounds) lo8 = j.lo8, hi8 = j.hi8, hi_low = j.hi_low;
  const auto v_lo8 = hn::Set(du, lo8), v_width = hn::Set(du, hi8 - lo8), v_hi8 = hn::Set(du, hi8);
  const auto v_hi_low = hn::Set(du, hi_low);
  const bool top_exact = hi_low == 255;
  int64_t counted = 0;
  for (int32_t r0 = 0; r0 < rows; r0 += group) {
    const int32_t n = std::min(group, rows - r0);
    if constexpr (R::kSkips) {
      bool may = !j.skip;
      for (int32_t l = 0; l < n && !may; ++l) may = R::may_change(j.bound, j.pixels[r0 + l]);
      if (!may) continue;
    }
    if (!TiltGroupFits(n, dv_row, N)) {  // not for the groups rows_per_tilt_group makes: plain loop
      Job part = j;
      std::vector<int32_t> ra, rb;
      if constexpr (!kLaneBounds) {
        ra.resize(static_cast<size_t>(count));
        rb.resize(static_cast<size_t>(count));
        for (int32_t k = 0; k < count; ++k) ra[size_t(k)] = plane_ra[k] - r0, rb[size_t(k)] = plane_rb[k] - r0;
        part.ra = ra.data();
        part.rb = rb.data();
      }
      part.rows = n;
      part.pv = pv + r0 * dv_row;
      part.pixels = j.pixels + r0;
      if constexpr (std::is_same_v<Job, TiltJobT<typename R::Acc>>)
        cast_tilt_scalar<R>(part);
      else
        cast_tri_column_scalar<R>(part);
      continue;
    }
    // Lanes past the group's last row hold later rows' positions; they are masked out and never stored.
    const auto r = hn::BitCast(du, hn::Add(iota, hn::Set(di, r0)));
    const auto lo = hn::Mul(r, row_lo);
    auto A = hn::Add(hn::Add(pv_hi, hn::Mul(r, row_hi)), hn::ShiftRight<8>(lo));
    auto L = hn::Add(pv_lo, hn::And(lo, low8));
    auto best = Start<kBestOp>(df);
    auto sum = hn::Zero(di), cnt = hn::Zero(di);
    const auto lanes = hn::FirstN(di, size_t(n));
    // The position of the group's row of smallest z, stepped with the planes.
    int64_t first = pv + int64_t(dv_row >= 0 ? r0 : r0 + n - 1) * dv_row;
    for (int32_t k = 0; k < count; ++k, A = hn::Add(A, dhi), L = hn::Add(L, dlo), first += dv_plane) {
      if (pf_per_plane) prefetch.step(pf_per_plane);
      const auto q = hn::Add(A, hn::ShiftRight<8>(L));
      hn::Mask<decltype(di)> valid;
      if constexpr (kLaneBounds) {
        const auto off = hn::Sub(q, v_lo8);
        const auto in = top_exact ? hn::Not(hn::Gt(off, v_width))
                                  : hn::Or(hn::Lt(off, v_width),
                                           hn::And(hn::Eq(q, v_hi8), hn::Not(hn::Gt(hn::And(L, low8), v_hi_low))));
        valid = hn::And(hn::RebindMask(di, in), lanes);
        if (hn::AllFalse(di, valid)) continue;
        counted += int64_t(hn::CountTrue(di, valid));
      } else {
        const int32_t ra = std::max(plane_ra[k], r0), rb = std::min(plane_rb[k], r0 + n - 1);
        if (ra > rb) continue;
        // The lanes of rows ra..rb.
        valid = hn::AndNot(hn::FirstN(di, size_t(ra - r0)), hn::FirstN(di, size_t(rb - r0 + 1)));
      }
      const int32_t zmin = std::max(int32_t(first >> kFracBits), 0);
      const auto t = hn::Sub(hn::BitCast(di, hn::ShiftRight<kWeightBits>(q)), hn::Set(di, zmin));
      const auto t1 = hn::Add(t, hn::Set(di, 1));
      const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(q, frac_mask))), scale);
      hn::Vec<decltype(df)> A0, A1, a, b;
      if constexpr (std::is_same_v<Window, TiltWindow>) {
        const auto wu = hn::Set(df, weights[k]);
        const uint16_t* l0 = lines[k] + zmin;
        A0 = Lerp(LoadVoxels(df, l0), LoadVoxels(df, l0 + su), wu);
        if constexpr (!kNarrow) A1 = Lerp(LoadVoxels(df, l0 + N), LoadVoxels(df, l0 + su + N), wu);
      } else {
        window(df, k, zmin, A0, A1);
      }
      if constexpr (kNarrow) {  // the window is one vector (masked-out lanes' indices wrap)
        const auto last = hn::Set(di, N - 1);
        a = hn::TableLookupLanes(A0, hn::IndicesFromVec(df, hn::And(t, last)));
        b = hn::TableLookupLanes(A0, hn::IndicesFromVec(df, hn::And(t1, last)));
      } else {
        Neighbours<decltype(df)>(df, t, t1).Pick(A0, A1, a, b);
      }
      const auto sample = Lerp(a, b, wv);
      if constexpr (kOp == Op::Sum) {
        sum = hn::Add(sum, hn::IfThenElseZero(valid, Round(df, sample)));
        cnt = hn::Sub(cnt, hn::VecFromMask(di, valid));
      } else {
        best = hn::IfThenElse(hn::RebindMask(df, valid), Combine<kOp>(best, sample), best);
      }
    }
    StoreGroup<R>(df, j.pixels + r0, n, best, sum, cnt);
  }
  if (j.prefetch) *j.prefetch = prefetch;
  if constexpr (kLaneBounds)
    if (j.counted) *j.counted += counted;
}
template <class R>
void CastTiltT(const TiltJobT<typename R::Acc>& j) {
  // Per plane, once for all the groups: its first z line and its u weight (the window: LoadWindow's, from zmin).
  thread_local std::vector<const uint16_t*> lines;
  thread_local std::vector<float> weights;
  lines.resize(size_t(j.count));
  weights.resize(size_t(j.count));
  int64_t pu = j.pu;
  for (int32_t k = 0; k < j.count; ++k, pu += j.du) {
    lines[size_t(k)] = j.block + (pu >> kFracBits) * j.su + int64_t(j.k0 + k) * j.sm;
    weights[size_t(k)] = weight_of(pu);
  }
  const TiltWindow window{lines.data(), weights.data(), j.su};
  // Rows close enough in z for a window of one vector (rows closer than one z voxel, e.g. of thick slices).
  const int32_t N = int32_t(hn::Lanes(hn::ScalableTag<float>()));
  if (N >= 4 && TiltGroupFits(j.group, j.dv_row, N, 1))
    j.lane_bounds ? CastTiltRows<R, true, true>(j, window) : CastTiltRows<R, false, true>(j, window);
  else
    j.lane_bounds ? CastTiltRows<R, true, false>(j, window) : CastTiltRows<R, false, false>(j, window);
}

// Trilinear samples of an image column (TriColumnJobT): sample k's window is the bilinear interpolation in x and y
// (sampling.hpp's trilinear, its first two steps) of the four z lines around the column's x, y position, and each
// row takes its z neighbours from it (the last step).
template <class R>
void CastTriColumnT(const TriColumnJobT<typename R::Acc>& j) {
  CastTiltRows<R, false, false>(j, [&](auto df, int32_t k, int32_t zmin, auto& A0, auto& A1) {
    const size_t N = hn::Lanes(df);
    const int64_t x = j.px + k * j.dx, y = j.py + k * j.dy;
    const auto wx = hn::Set(df, weight_of(x)), wy = hn::Set(df, weight_of(y));
    const uint16_t* l00 = j.block + (x >> kFracBits) * j.sx + (y >> kFracBits) * j.sy + zmin;
    const uint16_t *l10 = l00 + j.sx, *l01 = l00 + j.sy, *l11 = l00 + j.sx + j.sy;
    A0 = Lerp(Lerp(LoadVoxels(df, l00), LoadVoxels(df, l10), wx), Lerp(LoadVoxels(df, l01), LoadVoxels(df, l11), wx),
              wy);
    A1 = Lerp(Lerp(LoadVoxels(df, l00 + N), LoadVoxels(df, l10 + N), wx),
              Lerp(LoadVoxels(df, l01 + N), LoadVoxels(df, l11 + N), wx), wy);
  });
}

#if HWY_TARGET != HWY_SCALAR
// The steep kernel (see SteepJob): the block's planes go in chunks of RowPairs' vector of 16-bit lanes into the
// row-pair scratch; each row of the job then takes its columns on each plane of the chunk, SIMD across columns, one
// 64-bit load per sample, into a tile of per-pixel accumulators: unrounded best samples (Max, Min: started from the
// pixels, rounded once at the end), or sums of rounded samples and counts (Sum).
template <class R>
void CastSteepT(const SteepJobT<typename R::Acc>& j) {
  const hn::ScalableTag<float> df;
  const hn::ScalableTag<int32_t> di;
  const hn::ScalableTag<uint32_t> du;
  const int32_t N = int32_t(hn::Lanes(df));
  const int32_t Z = int32_t(hn::Lanes(RowPairTag()));  // planes per chunk
  constexpr bool kSum = R::kOp == Op::Sum;
  const int32_t E = j.edge;
  // Scratch rows hold 2 E values and the two of x = E (read with weight 0, kept 0); not a multiple of 64 elements
  // (rows at a power-of-two stride share cache sets).
  size_t rs = (2 * size_t(E) + 2 + 7) / 8 * 8;
  if (rs % 64 == 0) rs += 8;
  const size_t ps = size_t(E) * rs;
  thread_local std::vector<uint16_t> scratch;
  thread_local size_t scratch_rs = 0;
  if (scratch_rs != rs || scratch.size() < size_t(Z) * ps + 8) {
    scratch.assign(size_t(Z) * ps + 8, 0);
    scratch_rs = rs;
  }
  const size_t ts = size_t(j.cols) + size_t(N);  // tile row stride
  thread_local std::vector<float> best;
  thread_local std::vector<int32_t> sums, counts;
  if constexpr (kSum) {
    sums.assign(size_t(j.rows) * ts, 0);
    counts.assign(size_t(j.rows) * ts, 0);
  } else {
    best.resize(size_t(j.rows) * ts);
    for (int32_t i = 0; i < j.rows; ++i)
      for (int32_t c = 0; c < j.cols; ++c) best[size_t(i) * ts + size_t(c)] = float(j.pixels[i][c]);
  }
  const LaneSteps<decltype(du)> step0(du, j.ec[0]), step1(du, j.ec[1]);
  const auto frac_mask = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto scale = hn::Set(df, 1.0f / float(1u << kWeightBits));
  const auto row_bytes = hn::Set(di, int32_t(2 * rs));
  const auto one = hn::Set(di, 1);
  const int32_t chunks = (j.count + Z - 1) / Z;
  const size_t lines = j.prefetch ? j.prefetch->remaining() / size_t(chunks * j.rows + 1) + 1 : 0;
  for (int32_t z = 0; z < j.count; z += Z) {
    const int32_t nz = std::min(Z, j.count - z);
    RowPairs(j.block, E, j.k0 + z, nz, scratch.data(), rs, ps);
    for (int32_t i = 0; i < j.rows; ++i) {
      if (j.prefetch) j.prefetch->step(lines);
      const int32_t* ca = j.ca + size_t(i) * size_t(j.count);
      const int32_t* cb = j.cb + size_t(i) * size_t(j.count);
      float* brow = kSum ? nullptr : best.data() + size_t(i) * ts;
      int32_t* srow = kSum ? sums.data() + size_t(i) * ts : nullptr;
      int32_t* nrow = kSum ? counts.data() + size_t(i) * ts : nullptr;
      for (int32_t k = z; k < z + nz; ++k) {
        if (ca[k] > cb[k]) continue;
        const char* plane = reinterpret_cast<const char*>(scratch.data() + size_t(k - z) * ps);
        const int64_t b0 = j.base[2 * i] + k * j.d[0], b1 = j.base[2 * i + 1] + k * j.d[1];
        for (int32_t c = ca[k]; c <= cb[k]; c += N) {
          const int32_t n = cb[k] - c + 1;
          const auto tail = hn::FirstN(di, size_t(std::min(n, N)));
          const int64_t p0 = b0 + c * j.ec[0], p1 = b1 + c * j.ec[1];
          const auto q0 = step0.At(du, p0), q1 = step1.At(du, p1);
          const auto ix = hn::BitCast(di, hn::ShiftRight<kWeightBits>(q0));
          const auto iy = hn::BitCast(di, hn::ShiftRight<kWeightBits>(q1));
          // Byte offsets of the cells in the plane; lanes past the row's end read the plane's first cell.
          const auto at = hn::IfThenElseZero(tail, hn::Add(hn::Mul(iy, row_bytes), hn::ShiftLeft<2>(ix)));
          hn::Vec<decltype(df)> f00, f10, f01, f11;
          LoadCells(df, plane, at, f00, f10, f01, f11);
          const auto wu = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(q0, frac_mask))), scale);
          const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(q1, frac_mask))), scale);
          const auto smp = Lerp(Lerp(f00, f10, wu), Lerp(f01, f11, wu), wv);
          if constexpr (kSum) {
            hn::StoreU(hn::Add(hn::LoadU(di, srow + c), hn::IfThenElseZero(tail, Round(df, smp))), di, srow + c);
            hn::StoreU(hn::Add(hn::LoadU(di, nrow + c), hn::IfThenElseZero(tail, one)), di, nrow + c);
          } else {
            const auto acc = hn::LoadU(df, brow + c);
            hn::StoreU(hn::IfThenElse(hn::RebindMask(df, tail), Combine<R::kOp>(acc, smp), acc), df, brow + c);
          }
        }
      }
    }
  }
  for (int32_t i = 0; i < j.rows; ++i)
    for (int32_t c = 0; c < j.cols; ++c) {
      const size_t t = size_t(i) * ts + size_t(c);
      if constexpr (kSum) {
        j.pixels[i][c].sum += uint32_t(sums[t]);
        j.pixels[i][c].count += uint32_t(counts[t]);
      } else {
        j.pixels[i][c] = uint16_t(int32_t(best[t] + 0.5f));
      }
    }
}
bool SteepSupported() { return true; }
#else
template <class R>
void CastSteepT(const SteepJobT<typename R::Acc>& j) {
  cast_steep_scalar<R>(j);
}
bool SteepSupported() { return false; }
#endif

// out[i] = max(out[i], src[i]) (or min): one streaming pass, the floor a MIP frame is compared with.
template <Op kOp>
void ComposeInto(const uint16_t* HWY_RESTRICT src, uint16_t* HWY_RESTRICT out, size_t n) {
  const hn::ScalableTag<uint16_t> d;
  const size_t N = hn::Lanes(d);
  size_t i = 0;
  for (; i + N <= n; i += N) hn::StoreU(Combine<kOp>(hn::LoadU(d, out + i), hn::LoadU(d, src + i)), d, out + i);
  for (; i < n; ++i) out[i] = kOp == Op::Max ? std::max(out[i], src[i]) : std::min(out[i], src[i]);
}
// The ray kernels with reducer R: the accumulator of a segment's samples (a sum comes with its count).
template <class R, class T>
typename R::Acc AccumulatorOf(T reduced, int64_t count) {
  if constexpr (R::kOp == Op::Sum)
    return {reduced, uint64_t(count)};
  else
    return reduced;
}
template <class R>
typename R::Acc CastRayK(const Segment& s) {
  return AccumulatorOf<R>(CastSimdT<R::kOp>(s), s.count);
}
template <class R>
typename R::Acc CastTriK(const TriSegment& s) {
  return AccumulatorOf<R>(CastTriT<R::kOp>(s), s.count);
}

// dst[i] = merge(dst[i], src[i]): SIMD for MIP and MinIP.
template <class R>
void ComposeK(const typename R::Acc* HWY_RESTRICT src, typename R::Acc* HWY_RESTRICT dst, size_t n) {
  if constexpr (R::kOp == Op::Sum)
    for (size_t i = 0; i < n; ++i) R::merge(dst[i], src[i]);
  else
    ComposeInto<R::kOp>(src, dst, n);
}

template <class R>
KernelsOf<R> TableOf() {
  return {&CastRayK<R>, &CastTriK<R>, &CastColumnT<R>, &CastTiltT<R>, &CastTriColumnT<R>, &CastSteepT<R>, &ComposeK<R>};
}

// This target's kernels, one table per reducer.
const KernelSet* Kernels() {
  static const KernelSet set{TableOf<MaxReducer>(),
                             TableOf<MinReducer>(),
                             TableOf<MeanReducer>(),
                             {hwy::TargetName(HWY_TARGET), ColumnLanes(), SteepSupported(), &RowsPerTiltGroup}};
  return &set;
}

}  // namespace HWY_NAMESPACE
}  // namespace mipcast
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace mipcast {
HWY_EXPORT(Kernels);

namespace {
// The dispatch table index of a target bit set (as ChosenTarget::GetIndex computes it for this file's tables).
size_t index_of(int64_t targets) {
  return hwy::Num0BitsBelowLS1Bit_Nonzero64(
      uint64_t((HWY_CHOSEN_TARGET_SHIFT(targets) | HWY_CHOSEN_TARGET_MASK_SCALAR) & HWY_CHOSEN_TARGET_MASK_TARGETS));
}
}  // namespace

SimdTarget best_simd_target() { return SimdTarget{index_of(hwy::SupportedTargets())}; }

SimdTarget simd_target_named(const std::string& name) {
  if (name.empty()) return best_simd_target();
  std::string list;
  for (int64_t t : hwy::SupportedAndGeneratedTargets()) {
    if (name == hwy::TargetName(t)) return SimdTarget{index_of(t)};
    list += (list.empty() ? "" : ", ") + std::string(hwy::TargetName(t));
  }
  throw Error("simd target", "'" + name + "' is not available here (" + list + ")");
}

const KernelSet& kernel_set(SimdTarget t) { return *(*HWY_DISPATCH_TABLE(Kernels)[t.index])(); }
}  // namespace mipcast
#endif
