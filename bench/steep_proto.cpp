// Prototype kernels for steep views (principal axis z, issue 10), measured on one 49^3 block (block (5,5,3), interior)
// of the 512x512x376 phantom (0.7, 0.7, 1 mm) for the views of a 512x512 frame at zoom 1, elevations 60 and 80,
// azimuths 0, 20 and 45. Every variant takes exactly the block's samples (the engine's exact fixed-point
// membership), and its tile of pixels is checked against the scalar oracle (cast_scalar over the engine's per-ray
// segments) bit for bit. MIP only.
//
//   gather     today: per pixel, the ray's segment through the block (Clip per axis) and cast_simd (four 32-bit
//              gathers per vector of samples, SIMD along the ray), as Traversal::cast_planar does.
//   T+gather   (a) the block transposed to a scratch with z slowest and x fastest ([z][y][x]), then the same
//              per-ray loop and kernel with the scratch's strides (x neighbours adjacent: two 32-bit gathers).
//   runs       (c) per ray, SIMD over planes in the native block without gathers: one pass per distinct cell of a
//              vector of 16 planes, loading its four z lines contiguously (CastRuns).
//   YZ+tilt    azimuth 0 or 180 exactly (an image column keeps its x on every plane): y and z swapped per block,
//              then the engine's tilted column kernel (cast_tilt_simd), gather-free.
//   T+sweep2   (a) + plane sweep: per z plane, SIMD across the pixels of each image row of the block's footprint,
//              two 32-bit gathers of x pairs per vector from the L1-resident plane, the unrounded max in a float
//              tile per block, rounded once at the end.
//   T+sweep4   (b) as T+sweep2, but per plane a quad slice (the 4 corners of each cell in one 64-bit word) is
//              built in L1 first: one 64-bit gather per sample.
//   R+sweep1   as T+sweep4 without the quad slices: the block is transposed into a row-pair scratch
//              ([z][y][2x + m] = v(x, y + m)) in which one unaligned 64-bit load is a cell's four corners.
//   ...s       the same with scalar loads instead of the gather instruction.
//   sweep4s, sweep1s   T+sweep4s and R+sweep1s with the scratch made beforehand (what a z-slowest copy of the
//              volume kept beside the bricks would give): the sampling alone.
//   noload     sweep1s without any voxel load (wrong values, not checked): the floor of the sweep's arithmetic.
//   T+rows2, R+rows1, R+rows1s, rows1s, rows2   the sweeps with image rows outermost (SweepRows): each row takes its
//              planes in turn with exact integer c ranges (CRange), no per-lane membership masks.
// Every other variant's time includes its scratch (transpose, quad slices) per block, and the tile.
//
// Plain timing loop: median (min..max) of repeated runs of the whole block job in thread CPU time, one core, the
// block in cache (L2).
// Usage: mipcast_steep_proto [REPS [INNER [VARIANT]]].
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "bench/steep_proto.cpp"
#include <hwy/foreach_target.h>  // IWYU pragma: keep
#include <hwy/highway.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "mipcast/geometry.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/reducer.hpp"
#include "src/render/row_pairs-inl.h"
#include "src/render/segment.hpp"

#ifndef MIPCAST_STEEP_PROTO_SHARED
#define MIPCAST_STEEP_PROTO_SHARED
namespace mipcast {
namespace proto {

constexpr int kB = 48, kE = kB + 1;
constexpr int kRSShift = 6, kRS = 1 << kRSShift;  // scratch row stride (u16): x 0..48
constexpr int kPS = kE * kRS;                     // scratch plane stride: rows y 0..48
constexpr int kQS = 48;                           // quad slice row stride (u64): cells x 0..47
constexpr int kRS2 = 104;        // row-pair scratch row stride (u16): 2 x 49 values (a power of 2 slows the transpose)
constexpr int kPS2 = kE * kRS2;  // row-pair scratch plane stride: rows y 0..48
constexpr int kSY = 56, kXS = kB * kSY;  // y-fastest scratch for azimuths 0 and 180: z stride, x stride
constexpr int kPad = 64;                 // elements past the end of buffers that vector loads may touch

// One block's job for a view: everything is block-local. Sample (c, r, kl) (kl = local plane 0..kB-1) sits at the
// fixed-point position P_s = eb[s] + c ec[s] + r er[s] + kl d[s] along x (s = 0) and y (s = 1); it is the block's
// when 0 <= P_s <= hi (an interior block: hi = kB 2^32 - 1 on both axes).
struct SweepJob {
  const uint16_t* t;  // the transposed block [z][y][x] (strides 1, kRS, kPS), or the row-pair scratch (sweep1)
  uint64_t* quads;    // kB x kQS words (sweep4)
  int64_t eb[2], ec[2], er[2], d[2];
  int64_t hi;
  int c0, c1, r0, r1;  // footprint
  float* tile;         // (r1 - r0 + 1) rows of `tile_stride` floats, column c at c - c0
  int tile_stride;
};

}  // namespace proto
}  // namespace mipcast
#endif

HWY_BEFORE_NAMESPACE();
namespace mipcast {
namespace proto {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

#if HWY_TARGET == HWY_AVX2 || HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL
template <class V>
V Lerp(V a, V b, V w) {
  return hn::Add(a, hn::Mul(hn::Sub(b, a), w));
}

using mipcast::HWY_NAMESPACE::LaneSteps;
using mipcast::HWY_NAMESPACE::LoadCells;
using mipcast::HWY_NAMESPACE::RowPairs;
using mipcast::HWY_NAMESPACE::StoreBlock;
using mipcast::HWY_NAMESPACE::Transpose8;

// The groups of 8 x lines: the last is 41..48 (overlapping 41..47).
constexpr int kGroups = 7;
constexpr int kX0[kGroups] = {0, 8, 16, 24, 32, 40, kE - 8};

// The block [x][y][z] (z fastest, edge kE) into t[z][y][x] for planes z = 0..kB-1 (the planes a z-principal view
// samples in this block) and x, y = 0..kE-1. The x groups innermost, so that each scratch row is completed while
// its cache lines are in L1.
void Transpose(const uint16_t* HWY_RESTRICT v, uint16_t* HWY_RESTRICT t) {
  const hn::ScalableTag<uint16_t> d16;
  const size_t N = hn::Lanes(d16), NB = N / 8;
  for (size_t zc = 0; zc < size_t(kB); zc += N)
    for (int y = 0; y < kE; ++y)
      for (int g = 0; g < kGroups; ++g) {
        const int x0 = kX0[g];
        hn::Vec<decltype(d16)> c[8];
        Transpose8(d16, v + (size_t(x0) * kE + size_t(y)) * kE + zc, size_t(kE) * kE, c);
        uint16_t* dst = t + size_t(y) * kRS + size_t(x0);
        for (size_t b = 0; b < NB; ++b) {
          if (zc + 8 * b >= size_t(kB)) break;
          for (int j = 0; j < 8; ++j) StoreBlock(d16, c[j], b, dst + (zc + 8 * b + size_t(j)) * kPS);
        }
      }
}

// The block into s[x][z][y] (y fastest; strides kXS, kSY, 1) for planes z = 0..kB-1: y and z swapped within each x
// slice, so that the y lines at a fixed x and z are contiguous (the tilted column kernel's z lines).
void TransposeYZ(const uint16_t* HWY_RESTRICT v, uint16_t* HWY_RESTRICT t) {
  const hn::ScalableTag<uint16_t> d16;
  const size_t N = hn::Lanes(d16), NB = N / 8;
  for (int x = 0; x < kE; ++x)
    for (size_t zc = 0; zc < size_t(kB); zc += N)
      for (int g = 0; g < kGroups; ++g) {
        const int y0 = kX0[g];
        hn::Vec<decltype(d16)> c[8];
        Transpose8(d16, v + (size_t(x) * kE + size_t(y0)) * kE + zc, size_t(kE), c);
        uint16_t* dst = t + size_t(x) * kXS + size_t(y0);
        for (size_t b = 0; b < NB; ++b) {
          if (zc + 8 * b >= size_t(kB)) break;
          for (int j = 0; j < 8; ++j) StoreBlock(d16, c[j], b, dst + (zc + 8 * b + size_t(j)) * kSY);
        }
      }
}

// The block into the row-pair scratch u[z][y][2x + m] = v(x, y + m) (m = 0, 1; y = 0..kB-1, x = 0..kE-1): one
// unaligned 64-bit load at u + z kPS2 + y kRS2 + 2x is the cell's four corners v(x,y), v(x,y+1), v(x+1,y),
// v(x+1,y+1). The transposed rows y - 1 and y are interleaved (within 128-bit blocks, which hold 8 x each).
void TransposeRowPairs(const uint16_t* HWY_RESTRICT v, uint16_t* HWY_RESTRICT u) {
  RowPairs(v, kE, 0, kB, u, kRS2, kPS2);
}

// Quad slice of plane p (t + kl kPS): q[y kQS + x] = v(x,y) | v(x+1,y) << 16 | v(x,y+1) << 32 | v(x+1,y+1) << 48
// for the cells x, y = 0..kB-1.
void BuildQuads(const uint16_t* HWY_RESTRICT p, uint64_t* HWY_RESTRICT q) {
#if HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL
  // Two rounds of two-table permutes: 16-bit pairs along x, then 32-bit pairs of rows y and y + 1.
  alignas(64) int16_t i1[2][32];
  alignas(64) int32_t i2[2][16];
  for (int l = 0; l < 16; ++l) {
    i1[0][2 * l] = int16_t(l), i1[0][2 * l + 1] = int16_t(32 + l);
    i1[1][2 * l] = int16_t(16 + l), i1[1][2 * l + 1] = int16_t(48 + l);
  }
  for (int l = 0; l < 8; ++l) {
    i2[0][2 * l] = l, i2[0][2 * l + 1] = 16 + l;
    i2[1][2 * l] = 8 + l, i2[1][2 * l + 1] = 24 + l;
  }
  const __m512i lo16 = _mm512_load_si512(i1[0]), hi16 = _mm512_load_si512(i1[1]);
  const __m512i lo32 = _mm512_load_si512(i2[0]), hi32 = _mm512_load_si512(i2[1]);
  for (int y = 0; y < kB; ++y) {
    const uint16_t *a = p + size_t(y) * kRS, *c = a + kRS;
    uint64_t* out = q + size_t(y) * kQS;
    for (int x = 0; x < kB; x = x == 0 ? kB - 32 : kB) {  // x 0..31, then 16..47
      const __m512i A = _mm512_loadu_si512(a + x), A1 = _mm512_loadu_si512(a + x + 1);
      const __m512i C = _mm512_loadu_si512(c + x), C1 = _mm512_loadu_si512(c + x + 1);
      const __m512i AL = _mm512_permutex2var_epi16(A, lo16, A1), AH = _mm512_permutex2var_epi16(A, hi16, A1);
      const __m512i CL = _mm512_permutex2var_epi16(C, lo16, C1), CH = _mm512_permutex2var_epi16(C, hi16, C1);
      _mm512_storeu_si512(out + x, _mm512_permutex2var_epi32(AL, lo32, CL));
      _mm512_storeu_si512(out + x + 8, _mm512_permutex2var_epi32(AL, hi32, CL));
      _mm512_storeu_si512(out + x + 16, _mm512_permutex2var_epi32(AH, lo32, CH));
      _mm512_storeu_si512(out + x + 24, _mm512_permutex2var_epi32(AH, hi32, CH));
    }
  }
#else
  // Zero-extensions keep the order across 128-bit blocks.
  const hn::ScalableTag<uint32_t> d32;
  const hn::Rebind<uint16_t, decltype(d32)> d16;
  const hn::Repartition<uint64_t, decltype(d32)> d64;
  const hn::Half<decltype(d32)> dh;
  const size_t N = hn::Lanes(d32);
  for (int y = 0; y < kB; ++y) {
    const uint16_t *a = p + size_t(y) * kRS, *c = a + kRS;
    uint64_t* out = q + size_t(y) * kQS;
    for (size_t x = 0; x < size_t(kB); x += N) {
      const auto py = hn::Or(hn::PromoteTo(d32, hn::LoadU(d16, a + x)),
                             hn::ShiftLeft<16>(hn::PromoteTo(d32, hn::LoadU(d16, a + x + 1))));
      const auto py1 = hn::Or(hn::PromoteTo(d32, hn::LoadU(d16, c + x)),
                              hn::ShiftLeft<16>(hn::PromoteTo(d32, hn::LoadU(d16, c + x + 1))));
      hn::StoreU(hn::Or(hn::PromoteTo(d64, hn::LowerHalf(dh, py)),
                        hn::ShiftLeft<32>(hn::PromoteTo(d64, hn::LowerHalf(dh, py1)))),
                 d64, out + x);
      hn::StoreU(hn::Or(hn::PromoteTo(d64, hn::UpperHalf(dh, py)),
                        hn::ShiftLeft<32>(hn::PromoteTo(d64, hn::UpperHalf(dh, py1)))),
                 d64, out + x + N / 2);
    }
  }
#endif
}

void BuildAllQuads(const uint16_t* t, uint64_t* q) {
  for (int kl = 0; kl < kB; ++kl) BuildQuads(t + size_t(kl) * kPS, q);
}

// The c of the rows whose position b(r) + c ec lies in [0, hi] on one axis, widened by one on each side (the lanes'
// exact masks decide), for the rows of one plane in turn: b(r) moves by er per row. ec == 0: the row's base itself
// is checked, exactly.
struct Widen {
  bool flat;
  int64_t b, er, hi;
  double t1 = 0, t2 = 0, s1 = 0, s2 = 0;  // c bounds of the current row and their steps per row
  Widen(int64_t base, int64_t ec, int64_t er_, int64_t hi_) : flat(ec == 0), b(base), er(er_), hi(hi_) {
    if (flat) return;
    const double inv = 1.0 / double(ec);
    t1 = -double(base) * inv, t2 = double(hi - base) * inv;
    s1 = s2 = -double(er) * inv;
    if (ec < 0) std::swap(t1, t2);
  }
  void clamp(int& ca, int& cb) const {
    if (flat) {
      if (b < 0 || b > hi) cb = ca - 1;
      return;
    }
    ca = std::max(ca, int(std::floor(std::max(t1, -1e9))) - 1);
    cb = std::min(cb, int(std::floor(std::min(t2, 1e9))) + 1);
  }
  void next() {
    b += er;
    t1 += s1, t2 += s2;
  }
};

enum class Kind { Pairs, Quads, RowPairs };

// The plane sweep (see the file comment): Pairs: two 32-bit gathers of x pairs (rows y and y + 1) from the
// transposed plane; Quads: one 64-bit gather per sample from the plane's quad slice, built first; RowPairs: one
// 64-bit gather per sample from the row-pair scratch.
template <Kind kKind, bool kSoft = false, bool kNoLoad = false>
void Sweep(const SweepJob& j) {
  const hn::ScalableTag<float> df;
  const hn::ScalableTag<int32_t> di;
  const hn::ScalableTag<uint32_t> du;
  const int32_t N = int32_t(hn::Lanes(df));
  // Lane l's position P0 + l ec, exact in 32 bits: (P0 >> 8) + l (ec >> 8) + (((P0 & 255) + l (ec & 255)) >> 8).
  const LaneSteps<decltype(du)> step0(du, j.ec[0]), step1(du, j.ec[1]);
  const auto frac_mask = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto scale = hn::Set(df, 1.0f / float(1u << kWeightBits));
  const auto low16 = hn::Set(du, 0xFFFFu);
  const int32_t* t32 = reinterpret_cast<const int32_t*>(j.t);
  const uint64_t* t64 = reinterpret_cast<const uint64_t*>(j.t);
  const auto row_off = hn::Set(di, 2 * kRS);
  auto in_block = [&](int64_t b0, int64_t b1, int c) {
    const int64_t p0 = b0 + c * j.ec[0], p1 = b1 + c * j.ec[1];
    return p0 >= 0 && p0 <= j.hi && p1 >= 0 && p1 <= j.hi;
  };
  for (int kl = 0; kl < kB; ++kl) {
    if constexpr (kKind == Kind::Quads) BuildQuads(j.t + size_t(kl) * kPS, j.quads);
    const auto plane_off = hn::Set(di, 2 * kl * kPS);
    const hn::Repartition<int64_t, decltype(df)> di64;
    const auto plane_off64 = hn::Set(di64, int64_t(2) * kl * kPS2);
    const char* plane2 = reinterpret_cast<const char*>(j.t) + size_t(2) * kl * kPS2;
    // The rows with samples on this plane: the plane's cell square [0, kB]^2 mapped to pixel coordinates (c, r),
    // widened by one (the rows' c ranges decide exactly).
    int ra = j.r0, rb = j.r1;
    {
      const double det = double(j.ec[0]) * double(j.er[1]) - double(j.ec[1]) * double(j.er[0]);
      const double ox = double(j.eb[0] + kl * j.d[0]), oy = double(j.eb[1] + kl * j.d[1]), side = double(j.hi);
      double rmin = 1e300, rmax = -1e300;
      for (int corner = 0; corner < 4; ++corner) {
        const double X = (corner & 1 ? side : 0.0) - ox, Y = (corner & 2 ? side : 0.0) - oy;
        const double rr = (double(j.ec[0]) * Y - double(j.ec[1]) * X) / det;
        rmin = std::min(rmin, rr), rmax = std::max(rmax, rr);
      }
      ra = std::max(ra, int(std::floor(std::max(rmin, -1e9))) - 1);
      rb = std::min(rb, int(std::floor(std::min(rmax, 1e9))) + 2);
    }
    int64_t b0 = j.eb[0] + ra * j.er[0] + kl * j.d[0], b1 = j.eb[1] + ra * j.er[1] + kl * j.d[1];
    Widen w0(b0, j.ec[0], j.er[0], j.hi), w1(b1, j.ec[1], j.er[1], j.hi);
    for (int r = ra; r <= rb; ++r, b0 += j.er[0], b1 += j.er[1], w0.next(), w1.next()) {
      int ca = j.c0, cb = j.c1;
      w0.clamp(ca, cb);
      w1.clamp(ca, cb);
      // Exactly the row's samples (an interval within the widened one): scalar checks at its ends.
      while (ca <= cb && !in_block(b0, b1, ca)) ++ca;
      while (cb >= ca && !in_block(b0, b1, cb)) --cb;
      float* acc_row = j.tile + size_t(r - j.r0) * size_t(j.tile_stride) - j.c0;
      for (int c = ca; c <= cb; c += N) {
        const int n = cb - c + 1;
        const bool full = n >= N;
        const auto tail = hn::FirstN(di, size_t(std::min(n, N)));
        const int64_t p0 = b0 + c * j.ec[0], p1 = b1 + c * j.ec[1];
        const auto q0 = step0.At(du, p0), q1 = step1.At(du, p1);
        const auto ix = hn::BitCast(di, hn::ShiftRight<kWeightBits>(q0));
        const auto iy = hn::BitCast(di, hn::ShiftRight<kWeightBits>(q1));
        hn::Vec<decltype(du)> v0, v1;  // Pairs, Quads: x pairs of rows y and y + 1; RowPairs: y pairs at x, x + 1
        if constexpr (kKind == Kind::Pairs) {
          auto idx = hn::Add(hn::ShiftLeft<kRSShift>(iy), ix);
          if (!full) idx = hn::IfThenElseZero(tail, idx);
          const auto off = hn::Add(hn::Add(idx, idx), plane_off);
          v0 = hn::BitCast(du, hn::GatherOffset(di, t32, off));
          v1 = hn::BitCast(du, hn::GatherOffset(di, t32, hn::Add(off, row_off)));
        } else {
          const hn::Repartition<uint64_t, decltype(df)> d64;
          const hn::Half<decltype(di)> dhalf;
          auto idx = kKind == Kind::Quads ? hn::Add(hn::Mul(iy, hn::Set(di, kQS)), ix)  // elements
                                          : hn::Add(hn::Mul(iy, hn::Set(di, 2 * kRS2)), hn::ShiftLeft<2>(ix));  // bytes
          if (!full) idx = hn::IfThenElseZero(tail, idx);
          const auto lo = hn::PromoteTo(di64, hn::LowerHalf(dhalf, idx)),
                     hi = hn::PromoteTo(di64, hn::UpperHalf(dhalf, idx));
          hn::Vec<decltype(d64)> g0, g1;
          if constexpr (kNoLoad) {  // timing only: no voxel loads (wrong values)
            g0 = hn::BitCast(d64, lo);
            g1 = hn::BitCast(d64, hi);
          } else if constexpr (kSoft) {  // scalar loads instead of the gather instruction
            HWY_ALIGN int32_t ib[hn::MaxLanes(di)];
            HWY_ALIGN uint64_t gb[hn::MaxLanes(di)];
            hn::Store(idx, di, ib);
            if constexpr (kKind == Kind::Quads) {
              for (int l = 0; l < N; ++l) gb[l] = j.quads[ib[l]];
            } else {
              for (int l = 0; l < N; ++l) std::memcpy(&gb[l], plane2 + ib[l], 8);
            }
            g0 = hn::Load(d64, gb);
            g1 = hn::Load(d64, gb + N / 2);
          } else if constexpr (kKind == Kind::Quads) {
            g0 = hn::GatherIndex(d64, j.quads, lo);
            g1 = hn::GatherIndex(d64, j.quads, hi);
          } else {
            g0 = hn::GatherOffset(d64, t64, hn::Add(lo, plane_off64));
            g1 = hn::GatherOffset(d64, t64, hn::Add(hi, plane_off64));
          }
          v0 = hn::ConcatEven(du, hn::BitCast(du, g1), hn::BitCast(du, g0));
          v1 = hn::ConcatOdd(du, hn::BitCast(du, g1), hn::BitCast(du, g0));
        }
        hn::Vec<decltype(df)> f00, f10, f01, f11;
        if constexpr (kKind == Kind::RowPairs) {  // v0: v(x,y) | v(x,y+1) << 16, v1: the same at x + 1
          f00 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v0, low16)));
          f01 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v0)));
          f10 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v1, low16)));
          f11 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v1)));
        } else {
          f00 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v0, low16)));
          f10 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v0)));
          f01 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v1, low16)));
          f11 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v1)));
        }
        const auto wu = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(q0, frac_mask))), scale);
        const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(q1, frac_mask))), scale);
        const auto smp = Lerp(Lerp(f00, f10, wu), Lerp(f01, f11, wu), wv);
        const auto acc = hn::LoadU(df, acc_row + c);
        if (full)
          hn::StoreU(hn::Max(acc, smp), df, acc_row + c);
        else
          hn::StoreU(hn::IfThenElse(hn::RebindMask(df, tail), hn::Max(acc, smp), acc), df, acc_row + c);
      }
    }
  }
}
// The c of a row whose position base + k dk + c dc lies in [lo, hi], plane after plane, exactly: the engine's RowRange
// (src/render/engine.cpp), with quotient and remainder advanced by the plane step.
class CRange {
 public:
  CRange(int64_t base, int64_t dk, int64_t dc, int64_t lo, int64_t hi) {
    flat_ = dc == 0;
    if (flat_) {
      base_ = base, dk_ = dk, lo_ = lo, hi_ = hi;
      return;
    }
    d_ = dc > 0 ? dc : -dc;
    divide(dc > 0 ? lo - base : base - hi, qa_, ra_);
    divide(dc > 0 ? hi - base : base - lo, qb_, rb_);
    divide(dc > 0 ? -dk : dk, sq_, sr_);
  }
  void clamp(int& a, int& b) const {
    if (flat_) {
      if (base_ < lo_ || base_ > hi_) b = a - 1;
      return;
    }
    a = int(std::max<int64_t>(a, qa_ + (ra_ > 0 ? 1 : 0)));
    b = int(std::min<int64_t>(b, qb_));
  }
  void next() {
    if (flat_) {
      base_ += dk_;
      return;
    }
    step(qa_, ra_);
    step(qb_, rb_);
  }

 private:
  void divide(int64_t n, int64_t& q, int64_t& r) const {
    q = n / d_;
    r = n - q * d_;
    if (r < 0) r += d_, --q;
  }
  void step(int64_t& q, int64_t& r) const {
    q += sq_;
    r += sr_;
    if (r >= d_) r -= d_, ++q;
  }
  bool flat_ = false;
  int64_t d_ = 1, qa_ = 0, ra_ = 0, qb_ = 0, rb_ = 0, sq_ = 0, sr_ = 0;
  int64_t base_ = 0, dk_ = 0, lo_ = 0, hi_ = 0;
};

// The sweep with rows outermost: each image row of the footprint takes its samples plane after plane, its exact c
// range per plane from CRange (a few integer additions), so the row's tile stays in L1 and nothing is widened or
// checked per lane. Scratch: the transposed block (Pairs: two 32-bit gathers) or the row-pair scratch (RowPairs:
// one 64-bit load per sample, scalar loads when kSoft).
template <Kind kKind, bool kSoft>
void SweepRows(const SweepJob& j) {
  const hn::ScalableTag<float> df;
  const hn::ScalableTag<int32_t> di;
  const hn::ScalableTag<uint32_t> du;
  const hn::Repartition<uint64_t, decltype(df)> d64;
  const hn::Repartition<int64_t, decltype(df)> di64;
  const hn::Half<decltype(di)> dhalf;
  const int32_t N = int32_t(hn::Lanes(df));
  const LaneSteps<decltype(du)> step0(du, j.ec[0]), step1(du, j.ec[1]);
  const auto frac_mask = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto scale = hn::Set(df, 1.0f / float(1u << kWeightBits));
  const auto low16 = hn::Set(du, 0xFFFFu);
  const int32_t* t32 = reinterpret_cast<const int32_t*>(j.t);
  const uint64_t* t64 = reinterpret_cast<const uint64_t*>(j.t);
  const auto row_off = hn::Set(di, 2 * kRS);
  const auto rs2 = hn::Set(di, 2 * kRS2);
  for (int r = j.r0; r <= j.r1; ++r) {
    const int64_t B0 = j.eb[0] + r * j.er[0], B1 = j.eb[1] + r * j.er[1];
    CRange x(B0, j.d[0], j.ec[0], 0, j.hi), y(B1, j.d[1], j.ec[1], 0, j.hi);
    float* acc_row = j.tile + size_t(r - j.r0) * size_t(j.tile_stride) - j.c0;
    for (int kl = 0; kl < kB; ++kl, x.next(), y.next()) {
      int ca = j.c0, cb = j.c1;
      x.clamp(ca, cb);
      y.clamp(ca, cb);
      if (ca > cb) continue;
      const int64_t b0 = B0 + kl * j.d[0], b1 = B1 + kl * j.d[1];
      const char* plane = reinterpret_cast<const char*>(j.t) + size_t(2) * kl * (kKind == Kind::Pairs ? kPS : kPS2);
      for (int c = ca; c <= cb; c += N) {
        const int n = cb - c + 1;
        const bool full = n >= N;
        const auto tail = hn::FirstN(di, size_t(std::min(n, N)));
        const int64_t p0 = b0 + c * j.ec[0], p1 = b1 + c * j.ec[1];
        const auto q0 = step0.At(du, p0), q1 = step1.At(du, p1);
        const auto ix = hn::BitCast(di, hn::ShiftRight<kWeightBits>(q0));
        const auto iy = hn::BitCast(di, hn::ShiftRight<kWeightBits>(q1));
        hn::Vec<decltype(df)> f00, f10, f01, f11;
        if constexpr (kKind == Kind::Pairs) {
          auto idx = hn::Add(hn::ShiftLeft<kRSShift>(iy), ix);
          if (!full) idx = hn::IfThenElseZero(tail, idx);
          const auto off = hn::Add(idx, idx);
          const int32_t* base = reinterpret_cast<const int32_t*>(plane);
          const auto v0 = hn::BitCast(du, hn::GatherOffset(di, base, off));
          const auto v1 = hn::BitCast(du, hn::GatherOffset(di, base, hn::Add(off, row_off)));
          f00 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v0, low16)));
          f10 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v0)));
          f01 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v1, low16)));
          f11 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v1)));
          (void)t32;
        } else {
          auto idx = hn::Add(hn::Mul(iy, rs2), hn::ShiftLeft<2>(ix));  // bytes
          if (!full) idx = hn::IfThenElseZero(tail, idx);
          if constexpr (kSoft) {
            LoadCells(df, plane, idx, f00, f10, f01, f11);
          } else {
            const uint64_t* base = reinterpret_cast<const uint64_t*>(plane);
            const auto g0 = hn::GatherOffset(d64, base, hn::PromoteTo(di64, hn::LowerHalf(dhalf, idx)));
            const auto g1 = hn::GatherOffset(d64, base, hn::PromoteTo(di64, hn::UpperHalf(dhalf, idx)));
            const auto v0 = hn::ConcatEven(du, hn::BitCast(du, g1), hn::BitCast(du, g0));
            const auto v1 = hn::ConcatOdd(du, hn::BitCast(du, g1), hn::BitCast(du, g0));
            f00 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v0, low16)));
            f01 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v0)));
            f10 = hn::ConvertTo(df, hn::BitCast(di, hn::And(v1, low16)));
            f11 = hn::ConvertTo(df, hn::BitCast(di, hn::ShiftRight<16>(v1)));
          }
          (void)t64;
        }
        const auto wu = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(q0, frac_mask))), scale);
        const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(q1, frac_mask))), scale);
        const auto smp = Lerp(Lerp(f00, f10, wu), Lerp(f01, f11, wu), wv);
        const auto acc = hn::LoadU(df, acc_row + c);
        if (full)
          hn::StoreU(hn::Max(acc, smp), df, acc_row + c);
        else
          hn::StoreU(hn::IfThenElse(hn::RebindMask(df, tail), hn::Max(acc, smp), acc), df, acc_row + c);
      }
    }
  }
}
void Rows2(const SweepJob& j) { SweepRows<Kind::Pairs, false>(j); }
void Rows1(const SweepJob& j) { SweepRows<Kind::RowPairs, false>(j); }
void Rows1Soft(const SweepJob& j) { SweepRows<Kind::RowPairs, true>(j); }

// (c) One ray's segment (as cast_simd takes it), SIMD over planes in the native block (z fastest), without
// gathers: the lanes (planes) whose cell (floor x, floor y) is the same form a run, whose four z lines are loaded
// contiguously (16 planes at once) and blended into the lanes of the run; one pass per distinct cell of the vector.
// Steep rays keep their cell for 1 / |D| planes (about 4 at elevation 80, 1.2 at 60).
uint16_t CastRuns(const Segment& s) {
  const hn::ScalableTag<uint32_t> du;
  const hn::ScalableTag<int32_t> di;
  const hn::ScalableTag<float> df;
  const hn::Rebind<uint16_t, decltype(du)> d16;
  const int32_t N = int32_t(hn::Lanes(du));
  constexpr int kShift = kFracBits - kWeightBits;  // 8
  const auto iota = hn::Iota(di, 0);
  const auto ju = hn::BitCast(du, iota);
  const auto dhi_u = hn::Set(du, uint32_t(s.d[0] >> kShift)), dlo_u = hn::Set(du, uint32_t(s.d[0] & 255));
  const auto dhi_v = hn::Set(du, uint32_t(s.d[1] >> kShift)), dlo_v = hn::Set(du, uint32_t(s.d[1] & 255));
  const auto frac_mask = hn::Set(du, (1u << kWeightBits) - 1u);
  const auto scale = hn::Set(df, 1.0f / float(1u << kWeightBits));
  HWY_ALIGN int32_t lane_u[hn::MaxLanes(di)], lane_v[hn::MaxLanes(di)];
  auto best = hn::Zero(df);
  for (int32_t j0 = 0; j0 < s.count; j0 += N) {
    const int64_t pu = s.p0[0] + int64_t(j0) * s.d[0], pv = s.p0[1] + int64_t(j0) * s.d[1];
    const auto qu = hn::Add(hn::Add(hn::Set(du, uint32_t(pu >> kShift)), hn::Mul(ju, dhi_u)),
                            hn::ShiftRight<kShift>(hn::Add(hn::Set(du, uint32_t(pu & 255)), hn::Mul(ju, dlo_u))));
    const auto qv = hn::Add(hn::Add(hn::Set(du, uint32_t(pv >> kShift)), hn::Mul(ju, dhi_v)),
                            hn::ShiftRight<kShift>(hn::Add(hn::Set(du, uint32_t(pv & 255)), hn::Mul(ju, dlo_v))));
    const auto valid = hn::Lt(iota, hn::Set(di, s.count - j0));
    // Lanes past the end take lane 0's cell (no extra pass; masked out below).
    const auto iu =
        hn::IfThenElse(valid, hn::BitCast(di, hn::ShiftRight<kWeightBits>(qu)), hn::Set(di, int32_t(pu >> kFracBits)));
    const auto iv =
        hn::IfThenElse(valid, hn::BitCast(di, hn::ShiftRight<kWeightBits>(qv)), hn::Set(di, int32_t(pv >> kFracBits)));
    hn::Store(iu, di, lane_u);
    hn::Store(iv, di, lane_v);
    auto left = hn::FirstN(di, size_t(N));
    auto v00 = hn::Zero(du), v10 = v00, v01 = v00, v11 = v00;
    const uint16_t* z0 = s.block + s.k0 + j0;
    for (;;) {
      const intptr_t l = hn::FindFirstTrue(di, left);
      if (l < 0) break;
      const int32_t cu = lane_u[l], cv = lane_v[l];
      const auto run = hn::And(left, hn::And(hn::Eq(iu, hn::Set(di, cu)), hn::Eq(iv, hn::Set(di, cv))));
      const auto m = hn::RebindMask(du, run);
      const uint16_t* p = z0 + int64_t(cu) * s.su + int64_t(cv) * s.sv;
      v00 = hn::IfThenElse(m, hn::PromoteTo(du, hn::LoadU(d16, p)), v00);
      v10 = hn::IfThenElse(m, hn::PromoteTo(du, hn::LoadU(d16, p + s.su)), v10);
      v01 = hn::IfThenElse(m, hn::PromoteTo(du, hn::LoadU(d16, p + s.sv)), v01);
      v11 = hn::IfThenElse(m, hn::PromoteTo(du, hn::LoadU(d16, p + s.su + s.sv)), v11);
      left = hn::AndNot(run, left);
    }
    const auto wu = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qu, frac_mask))), scale);
    const auto wv = hn::Mul(hn::ConvertTo(df, hn::BitCast(di, hn::And(qv, frac_mask))), scale);
    const auto f00 = hn::ConvertTo(df, hn::BitCast(di, v00)), f10 = hn::ConvertTo(df, hn::BitCast(di, v10));
    const auto f01 = hn::ConvertTo(df, hn::BitCast(di, v01)), f11 = hn::ConvertTo(df, hn::BitCast(di, v11));
    const auto smp = Lerp(Lerp(f00, f10, wu), Lerp(f01, f11, wu), wv);
    best = hn::IfThenElse(hn::RebindMask(df, valid), hn::Max(best, smp), best);
  }
  return uint16_t(int32_t(hn::GetLane(hn::MaxOfLanes(df, best)) + 0.5f));
}

void Sweep2(const SweepJob& j) { Sweep<Kind::Pairs>(j); }
void Sweep4(const SweepJob& j) { Sweep<Kind::Quads>(j); }
void Sweep1(const SweepJob& j) { Sweep<Kind::RowPairs>(j); }
void Sweep4Soft(const SweepJob& j) { Sweep<Kind::Quads, true>(j); }
void Sweep1Soft(const SweepJob& j) { Sweep<Kind::RowPairs, true>(j); }
void Sweep1NoLoad(const SweepJob& j) { Sweep<Kind::RowPairs, false, true>(j); }

// Gather throughput alone, from an L1-resident buffer: `iters` gathers of each kind over precomputed index vectors
// (in ns per gather, written to out[0] for 16 x 32-bit, out[1] for 8 x 64-bit lanes (AVX3; AVX2: 8 and 4)).
void GatherSpeed(const uint16_t* buf, int iters, double* out) {
  const hn::ScalableTag<int32_t> di;
  const hn::Repartition<int64_t, decltype(di)> di64;
  const size_t N = hn::Lanes(di);
  HWY_ALIGN int32_t idx32[64 * 16];
  HWY_ALIGN int64_t idx64[64 * 8];
  uint32_t st = 12345;
  for (int i = 0; i < 64 * 16; ++i) idx32[i] = int32_t(((st = st * 1103515245u + 12345u) >> 8) % 4000) * 2;
  for (int i = 0; i < 64 * 8; ++i) idx64[i] = int64_t(((st = st * 1103515245u + 12345u) >> 8) % 4000) * 4;
  const int32_t* b32 = reinterpret_cast<const int32_t*>(buf);
  const int64_t* b64 = reinterpret_cast<const int64_t*>(buf);
  auto acc = hn::Zero(di);
  auto t0 = std::chrono::steady_clock::now();
  for (int it = 0; it < iters; ++it)
    for (int v = 0; v < 64; ++v)
      acc = hn::Xor(acc, hn::GatherOffset(di, b32, hn::Load(di, idx32 + (size_t(v) * N) % (64 * 16))));
  auto t1 = std::chrono::steady_clock::now();
  auto acc64 = hn::Zero(di64);
  for (int it = 0; it < iters; ++it)
    for (int v = 0; v < 64; ++v)
      acc64 = hn::Xor(acc64, hn::GatherOffset(di64, b64, hn::Load(di64, idx64 + (size_t(v) * N / 2) % (64 * 8))));
  auto t2 = std::chrono::steady_clock::now();
  out[0] = std::chrono::duration<double>(t1 - t0).count() * 1e9 / (64.0 * iters);
  out[1] = std::chrono::duration<double>(t2 - t1).count() * 1e9 / (64.0 * iters);
  out[2] = double(hn::GetLane(acc)) + double(hn::GetLane(acc64));  // keeps the loops
}
#else  // the prototype measures AVX3 and AVX2 only
void Transpose(const uint16_t*, uint16_t*) {}
void BuildAllQuads(const uint16_t*, uint64_t*) {}
void Sweep2(const SweepJob&) {}
void Sweep4(const SweepJob&) {}
void Sweep1(const SweepJob&) {}
void Sweep4Soft(const SweepJob&) {}
void Sweep1Soft(const SweepJob&) {}
void Sweep1NoLoad(const SweepJob&) {}
void Rows2(const SweepJob&) {}
void Rows1(const SweepJob&) {}
void Rows1Soft(const SweepJob&) {}
uint16_t CastRuns(const Segment&) { return 0; }
void GatherSpeed(const uint16_t*, int, double*) {}
void TransposeRowPairs(const uint16_t*, uint16_t*) {}
void TransposeYZ(const uint16_t*, uint16_t*) {}
#endif

// The tile's unrounded maxima, rounded once (sampling.hpp's int(s + 0.5f)), into 16-bit pixels.
void RoundTile(const float* tile, size_t n, uint16_t* out) {
  for (size_t i = 0; i < n; ++i) out[i] = uint16_t(int32_t(tile[i] + 0.5f));
}

const char* Name() { return hwy::TargetName(HWY_TARGET); }

}  // namespace HWY_NAMESPACE
}  // namespace proto
}  // namespace mipcast
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
#include "mipcast/schedule.hpp"
#include "src/volume/part.hpp"

namespace mipcast {
namespace proto {
HWY_EXPORT(Transpose);
HWY_EXPORT(BuildAllQuads);
HWY_EXPORT(Sweep2);
HWY_EXPORT(Sweep4);
HWY_EXPORT(Sweep1);
HWY_EXPORT(TransposeYZ);
HWY_EXPORT(Rows2);
HWY_EXPORT(Rows1);
HWY_EXPORT(Rows1Soft);
HWY_EXPORT(Sweep1NoLoad);
HWY_EXPORT(CastRuns);
HWY_EXPORT(Sweep4Soft);
HWY_EXPORT(Sweep1Soft);
HWY_EXPORT(GatherSpeed);
HWY_EXPORT(TransposeRowPairs);
HWY_EXPORT(RoundTile);
HWY_EXPORT(Name);

// The dispatch table index of a target (as kernel.cpp computes it).
size_t index_of(int64_t target) {
  return hwy::Num0BitsBelowLS1Bit_Nonzero64(
      uint64_t((HWY_CHOSEN_TARGET_SHIFT(target) | HWY_CHOSEN_TARGET_MASK_SCALAR) & HWY_CHOSEN_TARGET_MASK_TARGETS));
}
#define PROTO_CALL(i, f) (*HWY_DISPATCH_TABLE(f)[i])

// Traversal's Clip (src/render/engine.cpp): [ka, kb] narrowed to the k with lo <= base + k d <= hi, exactly.
void clip(int64_t base, int64_t d, int64_t lo, int64_t hi, int64_t& ka, int64_t& kb) {
  if (ka > kb) return;
  if (d == 0) {
    if (base < lo || base > hi) kb = ka - 1;
    return;
  }
  const double inv_d = 1.0 / double(d);
  double t1 = double(lo - base) * inv_d, t2 = double(hi - base) * inv_d;
  if (d < 0) std::swap(t1, t2);
  ka = std::max(ka, int64_t(std::ceil(t1)) - 1);
  kb = std::min(kb, int64_t(std::floor(t2)) + 1);
  auto ok = [&](int64_t k) {
    const int64_t p = base + k * d;
    return p >= lo && p <= hi;
  };
  while (ka <= kb && !ok(ka)) ++ka;
  while (kb >= ka && !ok(kb)) --kb;
}

struct Case {
  ViewSetup view;
  int64_t o[3];
  int c0, c1, r0, r1;
  int64_t samples = 0;
  std::vector<uint16_t> oracle;  // footprint tile, by rows
};

// The footprint of the interior block at o (Traversal::place for a parallel view without crop or slab).
void footprint(Case& cs) {
  const ViewSetup& v = cs.view;
  double cmin = 1e300, cmax = -1e300, rmin = 1e300, rmax = -1e300;
  for (int corner = 0; corner < 8; ++corner) {
    double A = 0, Bu = 0;
    for (int a = 0; a < 3; ++a) {
      const double X = double((corner >> a) & 1 ? cs.o[a] + kB : cs.o[a]) * v.spacing[a] - v.C[a];
      A += X * v.cam.r[a];
      Bu += X * v.cam.u[a];
    }
    const double c = A / v.pixel + v.width / 2.0 - 0.5, r = v.height / 2.0 - 0.5 - Bu / v.pixel;
    cmin = std::min(cmin, c), cmax = std::max(cmax, c), rmin = std::min(rmin, r), rmax = std::max(rmax, r);
  }
  cs.c0 = int(std::clamp(std::floor(cmin) - 1, 0.0, double(v.width)));
  cs.c1 = int(std::clamp(std::ceil(cmax) + 1, -1.0, v.width - 1.0));
  cs.r0 = int(std::clamp(std::floor(rmin) - 1, 0.0, double(v.height)));
  cs.r1 = int(std::clamp(std::ceil(rmax) + 1, -1.0, v.height - 1.0));
}

// Per pixel of the footprint, the ray's segment through the block (Traversal::cast_planar), reduced by `cast`
// into the tile (MIP accumulators). strides: of x, y, z in `block`.
template <class F>
int64_t per_ray(const Case& cs, const uint16_t* block, const int32_t* stride, uint16_t* tile, const F& cast) {
  const ViewSetup& v = cs.view;
  const int64_t lo = 0, hi = (int64_t(kB) << kFracBits) - 1;
  Segment seg{};
  seg.block = block;
  seg.su = stride[0];
  seg.sv = stride[1];
  seg.sm = stride[2];
  seg.d[0] = v.D[0];
  seg.d[1] = v.D[1];
  const int64_t base[2] = {cs.o[0] << kFracBits, cs.o[1] << kFracBits};
  const int w = cs.c1 - cs.c0 + 1;
  int64_t samples = 0;
  for (int r = cs.r0; r <= cs.r1; ++r)
    for (int c = cs.c0; c <= cs.c1; ++c) {
      int64_t ka = cs.o[2], kb = cs.o[2] + kB - 1;
      for (int s = 0; s < 2; ++s) clip(v.E[s] + c * v.Ec[s] + r * v.Er[s] - base[s], v.D[s], lo, hi, ka, kb);
      if (ka > kb) continue;
      for (int s = 0; s < 2; ++s) seg.p0[s] = v.pos(s, c, r, ka) - base[s];
      seg.k0 = int32_t(ka - cs.o[2]);
      seg.count = int32_t(kb - ka + 1);
      samples += seg.count;
      uint16_t& px = tile[size_t(r - cs.r0) * size_t(w) + size_t(c - cs.c0)];
      px = std::max(px, cast(seg));
    }
  return samples;
}

SweepJob sweep_job(const Case& cs, const uint16_t* t, uint64_t* quads, std::vector<float>& tile) {
  const ViewSetup& v = cs.view;
  SweepJob j{};
  j.t = t;
  j.quads = quads;
  for (int s = 0; s < 2; ++s) {
    j.eb[s] = v.E[s] + cs.o[2] * v.D[s] - (cs.o[s] << kFracBits);
    j.ec[s] = v.Ec[s];
    j.er[s] = v.Er[s];
    j.d[s] = v.D[s];
  }
  j.hi = (int64_t(kB) << kFracBits) - 1;
  j.c0 = cs.c0, j.c1 = cs.c1, j.r0 = cs.r0, j.r1 = cs.r1;
  j.tile_stride = cs.c1 - cs.c0 + 1 + 16;
  tile.assign(size_t(cs.r1 - cs.r0 + 1) * size_t(j.tile_stride) + kPad, 0.0f);
  j.tile = tile.data();
  return j;
}

// Median, min and max of repeated timings of f (each the whole job of one block), in seconds.
struct Timing {
  double med, min, max;
};
// This thread's CPU time in seconds (other developers share the cores: wall time would count their time slices).
double thread_seconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

template <class F>
Timing time_it(const F& f, int reps, int inner) {
  std::vector<double> t;
  for (int i = 0; i < 3; ++i) f();
  for (int i = 0; i < reps; ++i) {
    const double a = thread_seconds();
    for (int k = 0; k < inner; ++k) f();
    t.push_back((thread_seconds() - a) / inner);
  }
  std::sort(t.begin(), t.end());
  return {t[t.size() / 2], t.front(), t.back()};
}

int main_impl(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  int reps = 15, inner = 20;
  if (argc > 1) reps = std::max(3, std::atoi(argv[1]));
  if (argc > 2) inner = std::max(1, std::atoi(argv[2]));
  const std::string only = argc > 3 ? argv[3] : "";  // run only this variant (e.g. for perf)
  const std::array<int64_t, 3> dims{512, 512, 376};
  const std::array<double, 3> spacing{0.7, 0.7, 1.0};
  // Block (5, 5, 3) of the phantom: interior on every axis (blocks of 48: 11 x 11 x 8).
  const int64_t o[3] = {5 * kB, 5 * kB, 3 * kB};
  const Volume part = make_phantom(dims, spacing, {o[2], o[2] + kB}, 0);
  std::vector<uint16_t> blk(size_t(kE) * kE * kE + kPad, 0);  // [x][y][z]
  for (int x = 0; x < kE; ++x)
    for (int y = 0; y < kE; ++y)
      for (int z = 0; z < kE; ++z) blk[(size_t(x) * kE + y) * kE + z] = part.at(o[0] + x, o[1] + y, z);
  uint16_t bmin = 65535, bmax = 0;
  for (size_t i = 0; i < size_t(kE) * kE * kE; ++i) bmin = std::min(bmin, blk[i]), bmax = std::max(bmax, blk[i]);
  std::printf("block (5,5,3) of phantom 512x512x376 (0.7,0.7,1 mm): raw %u..%u; 512x512 image, zoom 1\n", bmin, bmax);
  std::vector<uint16_t> tr(size_t(kB) * kPS + kPad, 0);
  std::vector<uint64_t> quads(size_t(kB) * kQS + kPad, 0);
  std::vector<uint16_t> rowpairs(size_t(kB) * kPS2 + kPad, 0);
  std::vector<uint16_t> yz(size_t(kE) * kXS + kPad, 0);
  const int32_t native[3] = {kE * kE, kE, 1}, transposed[3] = {1, kRS, kPS};

  std::vector<std::pair<std::string, size_t>> targets;  // name, index into this file's tables
  for (const char* want : {"AVX3", "AVX2"})
    for (int64_t t : hwy::SupportedAndGeneratedTargets())
      if (std::string(hwy::TargetName(t)) == want) targets.push_back({want, index_of(t)});

  // Scratch costs alone.
  for (const auto& [name, ti] : targets) {
    const Timing tt = time_it([&] { PROTO_CALL(ti, Transpose)(blk.data(), tr.data()); }, reps, inner);
    const Timing tq = time_it([&] { PROTO_CALL(ti, BuildAllQuads)(tr.data(), quads.data()); }, reps, inner);
    const Timing tp = time_it([&] { PROTO_CALL(ti, TransposeRowPairs)(blk.data(), rowpairs.data()); }, reps, inner);
    std::printf(
        "%s scratch per block, us median (min..max): transpose %.2f (%.2f..%.2f), quad slices of 48 planes %.2f "
        "(%.2f..%.2f), row-pair transpose %.2f (%.2f..%.2f)\n",
        name.c_str(), tt.med * 1e6, tt.min * 1e6, tt.max * 1e6, tq.med * 1e6, tq.min * 1e6, tq.max * 1e6, tp.med * 1e6,
        tp.min * 1e6, tp.max * 1e6);
  }
  for (const auto& [name, ti] : targets) {
    double g[3] = {1e9, 1e9, 0};  // the best of 5 trials (wall time: other developers share the cores)
    for (int trial = 0; trial < 5; ++trial) {
      double t[3];
      PROTO_CALL(ti, GatherSpeed)(rowpairs.data(), 2000, t);
      g[0] = std::min(g[0], t[0]), g[1] = std::min(g[1], t[1]), g[2] += t[2];
    }
    std::printf(
        "%s gather alone (L1, random): %.2f ns per 32-bit gather of a full vector, %.2f ns per 64-bit gather%s\n",
        name.c_str(), g[0], g[1], g[2] == 0.12345 ? " " : "");
  }
  // Scratch checks.
  for (const auto& [name, ti] : targets) {
    std::fill(tr.begin(), tr.end(), 0);
    std::fill(rowpairs.begin(), rowpairs.end(), 0);
    PROTO_CALL(ti, Transpose)(blk.data(), tr.data());
    PROTO_CALL(ti, TransposeRowPairs)(blk.data(), rowpairs.data());
    for (int z = 0; z < kB; ++z)
      for (int y = 0; y < kE; ++y)
        for (int x = 0; x < kE; ++x) {
          const uint16_t want = blk[(size_t(x) * kE + y) * kE + z];
          if (tr[size_t(z) * kPS + y * kRS + x] != want ||
              (y < kB && rowpairs[size_t(z) * kPS2 + y * kRS2 + 2 * x] != want) ||
              (y > 0 && rowpairs[size_t(z) * kPS2 + (y - 1) * kRS2 + 2 * x + 1] != want)) {
            std::printf("%s: scratch wrong at %d %d %d\n", name.c_str(), x, y, z);
            return 1;
          }
        }
  }

  bool all_exact = true;
  std::printf("\n%-6s %-4s %-4s %-9s %7s %9s  %-22s %-24s %s\n", "target", "el", "az", "variant", "samples", "us/block",
              "G samples/s med (min..max)", "", "exact");
  for (double el : {60.0, 80.0})
    for (double az : {0.0, 20.0, 45.0}) {
      Case cs;
      ViewParams vp;
      vp.azimuth = az;
      vp.elevation = el;
      vp.width = vp.height = 512;
      cs.view = make_view(dims, spacing, vp);
      if (cs.view.m != 2) {
        std::printf("el %g az %g: principal axis %d, not z\n", el, az, cs.view.m);
        continue;
      }
      for (int a = 0; a < 3; ++a) cs.o[a] = o[a];
      footprint(cs);
      const int w = cs.c1 - cs.c0 + 1, h = cs.r1 - cs.r0 + 1;
      cs.oracle.assign(size_t(w) * size_t(h), 0);
      cs.samples = per_ray(cs, blk.data(), native, cs.oracle.data(),
                           [](const Segment& s) { return cast_scalar<MaxReducer>(s); });
      for (const auto& [name, ti] : targets) {
        const SimdTarget kt = simd_target_named(name);
        std::vector<uint16_t> img(cs.oracle.size());
        std::vector<float> tile;
        auto wanted = [&](const char* variant) { return only.empty() || only == variant; };
        auto report = [&](const char* variant, const Timing& tm, bool exact) {
          all_exact = all_exact && exact;
          std::printf("%-6s %-4g %-4g %-9s %7lld %9.2f  %.3f (%.3f..%.3f)%12s %s\n", name.c_str(), el, az, variant,
                      (long long)cs.samples, tm.med * 1e6, cs.samples / tm.med * 1e-9, cs.samples / tm.max * 1e-9,
                      cs.samples / tm.min * 1e-9, "", exact ? "bit-exact" : "MISMATCH");
        };
        // today
        auto today = [&] {
          std::fill(img.begin(), img.end(), 0);
          per_ray(cs, blk.data(), native, img.data(), [&](const Segment& s) { return cast_simd(kt, s, Op::Max); });
        };
        today();
        bool ok = img == cs.oracle;
        if (wanted("gather")) report("gather", time_it(today, reps, inner), ok);
        // (a) transpose + the same kernel with the scratch's strides (Pairs::U)
        auto tgather = [&] {
          PROTO_CALL(ti, Transpose)(blk.data(), tr.data());
          std::fill(img.begin(), img.end(), 0);
          per_ray(cs, tr.data(), transposed, img.data(), [&](const Segment& s) { return cast_simd(kt, s, Op::Max); });
        };
        tgather();
        ok = img == cs.oracle;
        if (wanted("T+gather")) report("T+gather", time_it(tgather, reps, inner), ok);
        // (c) cell runs along the ray, native block
        auto runs = [&] {
          std::fill(img.begin(), img.end(), 0);
          per_ray(cs, blk.data(), native, img.data(), [&](const Segment& s) { return PROTO_CALL(ti, CastRuns)(s); });
        };
        runs();
        ok = img == cs.oracle;
        if (wanted("runs")) report("runs", time_it(runs, reps, inner), ok);
        // Azimuth 0 or 180 exactly: an image column keeps its x on every plane (Ec_y, Er_x and D_x are exactly 0),
        // so its rows take y neighbours from one pair of contiguous y lines per plane (x = ix, ix + 1, the column's
        // one x weight): the engine's tilted column kernel (cast_tilt_simd) on the y-fastest scratch s[x][z][y].
        if (cs.view.Ec[1] == 0 && cs.view.Er[0] == 0 && cs.view.D[0] == 0) {
          const int rows = h;
          const int32_t group = rows_per_tilt_group(kt, cs.view.Er[1]);
          std::vector<uint16_t> cols(size_t(w) * size_t(rows));
          std::vector<int32_t> ra(kB), rb(kB);
          auto column = [&] {
            PROTO_CALL(ti, TransposeYZ)(blk.data(), yz.data());
            std::fill(cols.begin(), cols.end(), 0);
            const int64_t hi = (int64_t(kB) << kFracBits) - 1;
            TiltJob job{};
            job.block = yz.data();
            job.su = kXS;
            job.sm = kSY;
            job.du = 0;
            job.k0 = 0;
            job.count = kB;
            job.rows = rows;
            job.dv_row = cs.view.Er[1];
            job.dv_plane = cs.view.D[1];
            job.group = group;
            job.ra = ra.data();
            job.rb = rb.data();
            const int64_t ebx = cs.view.E[0] - (cs.o[0] << kFracBits);
            const int64_t eby = cs.view.E[1] + cs.o[2] * cs.view.D[1] - (cs.o[1] << kFracBits);
            for (int k = 0; k < kB; ++k) {  // rows with their y in the block on plane k (exact)
              int64_t a = 0, b = rows - 1;
              clip(eby + cs.r0 * cs.view.Er[1] + k * cs.view.D[1], cs.view.Er[1], 0, hi, a, b);
              ra[size_t(k)] = int32_t(a), rb[size_t(k)] = int32_t(b);
            }
            for (int c = cs.c0; c <= cs.c1; ++c) {
              const int64_t px = ebx + c * cs.view.Ec[0];
              if (px < 0 || px > hi) continue;
              job.pu = px;
              job.pv = eby + cs.r0 * cs.view.Er[1];
              job.pixels = cols.data() + size_t(c - cs.c0) * size_t(rows);
              cast_tilt_simd(kt, job, Op::Max);
            }
            for (int r = 0; r < rows; ++r)
              for (int c = 0; c < w; ++c)
                img[size_t(r) * size_t(w) + size_t(c)] = cols[size_t(c) * size_t(rows) + size_t(r)];
          };
          column();
          ok = img == cs.oracle;
          all_exact = all_exact && ok;
          if (wanted("YZ+tilt")) report("YZ+tilt", time_it(column, reps, inner), ok);
        }
        // plane sweeps
        // Kinds 5 and 6: kinds 3 and 4 with the scratch made beforehand (a z-slowest copy of the volume kept
        // beside the bricks instead of a transpose per block and frame).
        PROTO_CALL(ti, Transpose)(blk.data(), tr.data());
        PROTO_CALL(ti, TransposeRowPairs)(blk.data(), rowpairs.data());
        for (int kind = 0; kind < 13; ++kind) {
          static const char* const names[] = {"T+sweep2", "T+sweep4", "R+sweep1", "T+sweep4s", "R+sweep1s",
                                              "sweep4s",  "sweep1s",  "noload",   "T+rows2",   "R+rows1",
                                              "R+rows1s", "rows1s",   "rows2"};
          auto sweep = [&] {
            const bool rp = kind == 2 || kind == 4 || kind == 6 || kind == 7 || kind == 9 || kind == 10 || kind == 11;
            if (kind < 5 || (kind >= 8 && kind <= 10)) {
              if (!rp)
                PROTO_CALL(ti, Transpose)(blk.data(), tr.data());
              else
                PROTO_CALL(ti, TransposeRowPairs)(blk.data(), rowpairs.data());
            }
            const SweepJob j = sweep_job(cs, rp ? rowpairs.data() : tr.data(), quads.data(), tile);
            switch (kind) {
              case 0:
                PROTO_CALL(ti, Sweep2)(j);
                break;
              case 1:
                PROTO_CALL(ti, Sweep4)(j);
                break;
              case 2:
                PROTO_CALL(ti, Sweep1)(j);
                break;
              case 3:
              case 5:
                PROTO_CALL(ti, Sweep4Soft)(j);
                break;
              case 7:
                PROTO_CALL(ti, Sweep1NoLoad)(j);
                break;
              case 8:
              case 12:
                PROTO_CALL(ti, Rows2)(j);
                break;
              case 9:
                PROTO_CALL(ti, Rows1)(j);
                break;
              case 10:
              case 11:
                PROTO_CALL(ti, Rows1Soft)(j);
                break;
              default:
                PROTO_CALL(ti, Sweep1Soft)(j);
                break;
            }
            for (int r = 0; r < h; ++r) PROTO_CALL(ti, RoundTile)
            (j.tile + size_t(r) * size_t(j.tile_stride), size_t(w), img.data() + size_t(r) * size_t(w));
          };
          sweep();
          ok = kind == 7 || img == cs.oracle;  // kind 7 does no voxel loads: a timing floor only
          if (!ok) {
            int bad = 0;
            for (size_t i = 0; i < img.size() && bad < 5; ++i)
              if (img[i] != cs.oracle[i]) {
                std::printf("  %s: mismatch at r %d c %d: %u vs oracle %u\n", names[kind], int(i / w) + cs.r0,
                            int(i % w) + cs.c0, img[i], cs.oracle[i]);
                ++bad;
              }
          }

          all_exact = all_exact && ok;
          if (wanted(names[kind])) report(names[kind], time_it(sweep, reps, inner), ok);
        }
      }
      std::printf("   (footprint %dx%d pixels, %lld samples = %.2f per owned voxel)\n", w, h, (long long)cs.samples,
                  double(cs.samples) / (double(kB) * kB * kB));
    }
  std::printf("\n%s\n", all_exact ? "all variants bit-exact against the scalar oracle" : "SOME VARIANT MISMATCHES");
  return all_exact ? 0 : 1;
}

}  // namespace proto
}  // namespace mipcast

int main(int argc, char** argv) { return mipcast::proto::main_impl(argc, argv); }
#endif
