// Internal, per SIMD target (Highway's -inl.h pattern: compiled once per target by each file that includes it after
// foreach_target.h): the row-pair scratch of a block, in which one unaligned 64-bit load is a cell's four corners.
#if defined(MIPCAST_ROW_PAIRS_INL_H_) == defined(HWY_TARGET_TOGGLE)
#ifdef MIPCAST_ROW_PAIRS_INL_H_
#undef MIPCAST_ROW_PAIRS_INL_H_
#else
#define MIPCAST_ROW_PAIRS_INL_H_
#endif

#include <hwy/highway.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "mipcast/geometry.hpp"

HWY_BEFORE_NAMESPACE();
namespace mipcast {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

#if HWY_TARGET != HWY_SCALAR
// Stores 128-bit block b of v at p.
template <class D, class V>
HWY_INLINE void StoreBlock(D d, V v, size_t b, uint16_t* p) {
  if constexpr (hn::MaxLanes(D()) * sizeof(hn::TFromD<D>) <= 16) {
    (void)b;
    hn::StoreU(v, d, p);
  } else {
    const hn::Half<D> dh;
    constexpr size_t hb = hn::MaxLanes(hn::Half<D>()) * sizeof(hn::TFromD<D>) / 16;
    if (b < hb)
      StoreBlock(dh, hn::LowerHalf(dh, v), b, p);
    else
      StoreBlock(dh, hn::UpperHalf(dh, v), b - hb, p);
  }
}

// Eight z lines, `line` elements apart from src, transposed within each 128-bit block: c[j], block b, holds the
// lines' values at z offset 8 b + j (three rounds of interleaves).
template <class D16>
HWY_INLINE void Transpose8(D16 d16, const uint16_t* src, size_t line, hn::Vec<D16>* c) {
  const hn::Repartition<uint32_t, D16> d32;
  const hn::Repartition<uint64_t, D16> d64;
  hn::Vec<D16> r[8];
  for (int i = 0; i < 8; ++i) r[i] = hn::LoadU(d16, src + size_t(i) * line);
  hn::Vec<decltype(d32)> a[8];
  for (int i = 0; i < 4; ++i) {
    a[2 * i] = hn::BitCast(d32, hn::InterleaveLower(d16, r[2 * i], r[2 * i + 1]));
    a[2 * i + 1] = hn::BitCast(d32, hn::InterleaveUpper(d16, r[2 * i], r[2 * i + 1]));
  }
  hn::Vec<decltype(d64)> b[8];
  for (int h = 0; h < 2; ++h)
    for (int i = 0; i < 2; ++i) {
      b[4 * h + 2 * i] = hn::BitCast(d64, hn::InterleaveLower(d32, a[4 * h + i], a[4 * h + i + 2]));
      b[4 * h + 2 * i + 1] = hn::BitCast(d64, hn::InterleaveUpper(d32, a[4 * h + i], a[4 * h + i + 2]));
    }
  for (int i = 0; i < 4; ++i) {
    c[2 * i] = hn::BitCast(d16, hn::InterleaveLower(d64, b[i], b[i + 4]));
    c[2 * i + 1] = hn::BitCast(d16, hn::InterleaveUpper(d64, b[i], b[i + 4]));
  }
}

// Planes z0..z0+nz-1 of a block (edge E, z fastest) into the row-pair scratch u[z][y][2 x + m] = v(x, y + m)
// (rows `rs` elements apart, planes `ps`; y = 0..E-1, x = 0..E-1; v(x, E) reads as 0): one unaligned 64-bit load
// at 2 x of row y is a cell's four corners. Groups of 8 x lines (the last one overlapping its neighbour), whole
// vectors of z values (reading up to a vector past a z line: the bricks' padding), rows y - 1 and y interleaved.
// Writes whole groups of 8 planes (up to the next multiple of 8 after nz). Vectors of at most 16 lanes: 16 planes at a
// time divide the 48 planes of a default block.
using RowPairTag = hn::CappedTag<uint16_t, 16>;
inline void RowPairs(const uint16_t* HWY_RESTRICT v, int32_t E, int32_t z0, int32_t nz, uint16_t* HWY_RESTRICT u,
                     size_t rs, size_t ps) {
  const RowPairTag d16;
  using V = hn::Vec<decltype(d16)>;
  const size_t N = hn::Lanes(d16), NB = N / 8;
  constexpr int kMaxGroups = 32;  // edge up to 256
  const int groups = (E + 7) / 8;
  V prev[kMaxGroups][8];
  for (size_t zc = 0; zc < size_t(nz); zc += N)
    for (int32_t y = 0; y <= E; ++y)
      for (int g = 0; g < groups; ++g) {
        const int32_t x0 = std::min(8 * g, E - 8);
        V c[8];
        if (y < E) {
          Transpose8(d16, v + (size_t(x0) * size_t(E) + size_t(y)) * size_t(E) + size_t(z0) + zc, size_t(E) * size_t(E),
                     c);
        } else {
          for (int i = 0; i < 8; ++i) c[i] = hn::Zero(d16);
        }
        if (y > 0) {
          uint16_t* dst = u + size_t(y - 1) * rs + 2 * size_t(x0);
          for (int i = 0; i < 8; ++i) {
            const V lo = hn::InterleaveLower(d16, prev[g][i], c[i]), hi = hn::InterleaveUpper(d16, prev[g][i], c[i]);
            for (size_t b = 0; b < NB && zc + 8 * b < size_t(nz); ++b) {
              uint16_t* row = dst + (zc + 8 * b + size_t(i)) * ps;
              StoreBlock(d16, lo, b, row);
              StoreBlock(d16, hi, b, row + 8);
            }
          }
        }
        for (int i = 0; i < 8; ++i) prev[g][i] = c[i];
      }
}

// The fixed-point positions p + l step of lanes l = 0, 1, ... as P >> 8 (the integer index and the weight bits),
// exact in 32-bit lanes for positions in [0, 2^40): P >> 8 = (p >> 8) + l (step >> 8) + (((p & 255) + l (step & 255))
// >> 8), in modular arithmetic.
template <class DU>
struct LaneSteps {
  static constexpr int kShift = kFracBits - kWeightBits;
  hn::Vec<DU> hi, lo;
  LaneSteps(DU du, int64_t step) {
    const auto l = hn::Iota(du, 0);
    hi = hn::Mul(l, hn::Set(du, uint32_t(step >> kShift)));
    lo = hn::Mul(l, hn::Set(du, uint32_t(step & 255)));
  }
  hn::Vec<DU> At(DU du, int64_t p) const {
    return hn::Add(hn::Add(hn::Set(du, uint32_t(p >> kShift)), hi),
                   hn::ShiftRight<kShift>(hn::Add(hn::Set(du, uint32_t(p & 255)), lo)));
  }
};

// The four corners of the cells at byte offsets `at` of a row-pair plane, as floats: f00 at (x, y), f10 at (x + 1, y),
// f01 at (x, y + 1), f11 at (x + 1, y + 1). One scalar 64-bit load per lane.
template <class DF>
HWY_INLINE void LoadCells(DF df, const char* plane, hn::Vec<hn::RebindToSigned<DF>> at, hn::Vec<DF>& f00,
                          hn::Vec<DF>& f10, hn::Vec<DF>& f01, hn::Vec<DF>& f11) {
  const hn::RebindToSigned<DF> di;
  const hn::RebindToUnsigned<DF> du;
  const hn::Repartition<uint64_t, DF> d64;
  const size_t N = hn::Lanes(df);
  HWY_ALIGN int32_t ib[hn::MaxLanes(di)];
  HWY_ALIGN uint64_t gb[hn::MaxLanes(di)];
  hn::Store(at, di, ib);
  for (size_t l = 0; l < N; ++l) std::memcpy(&gb[l], plane + ib[l], 8);
  const auto g0 = hn::BitCast(du, hn::Load(d64, gb)), g1 = hn::BitCast(du, hn::Load(d64, gb + N / 2));
  const auto v0 = hn::ConcatEven(du, g1, g0), v1 = hn::ConcatOdd(du, g1, g0);  // at x and x + 1: y, y + 1
  const auto low16 = hn::Set(du, 0xFFFFu);
  f00 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v0, low16)));
  f01 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v0)));
  f10 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v1, low16)));
  f11 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v1)));
}

#endif  // HWY_TARGET != HWY_SCALAR

}  // namespace HWY_NAMESPACE
}  // namespace mipcast
HWY_AFTER_NAMESPACE();

#endif  // include guard
