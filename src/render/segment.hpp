#pragma once
// Internal: one ray through one block, the unit of work of the sampling kernels.
#include <cstddef>
#include <cstdint>
#include <string>
#include <type_traits>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/reducer.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Brings the next block into cache a little at a time while the current block is cast (the kernels visit
/// a block's cache lines in an order the hardware prefetcher cannot follow). Spreading the requests over
/// the work matters: a burst of them fills the core's miss buffers and stalls it.
class Prefetcher {
 public:
  /// The whole block.
  void start(const uint16_t* block, size_t elems) { start(block, elems, elems, 1); }
  /// `runs` runs of `run` elements, `stride` elements apart, from `first` (the part of a block a view reads).
  void start(const uint16_t* first, size_t run, size_t stride, size_t runs) {
    base_ = reinterpret_cast<const char*>(first);
    run_bytes_ = run * sizeof(uint16_t);
    stride_bytes_ = stride * sizeof(uint16_t);
    runs_left_ = first ? runs : 0;
    p_ = base_;
    end_ = runs_left_ ? base_ + run_bytes_ : base_;
  }
  size_t remaining() const {
    if (runs_left_ == 0) return 0;
    return size_t(end_ - p_) / 64 + (runs_left_ - 1) * (run_bytes_ / 64 + 1);
  }
  void step(size_t lines) {
    while (lines > 0 && runs_left_ > 0) {
      // Local copies: the kernels call this per plane, and the members would be stored at every line.
      const char* p = p_;
      const char* const end = end_;
      for (; lines > 0 && p < end; --lines, p += 64) __builtin_prefetch(p, 0, 2);
      p_ = p;
      if (p >= end && --runs_left_ > 0) {
        base_ += stride_bytes_;
        p_ = base_;
        end_ = base_ + run_bytes_;
      }
    }
  }
  void finish() { step(remaining()); }

 private:
  const char *base_ = nullptr, *p_ = nullptr, *end_ = nullptr;
  size_t run_bytes_ = 0, stride_bytes_ = 0, runs_left_ = 0;
};

/// Samples j = 0 .. count-1 lie on block-local plane k0 + j at the local fixed-point in-plane positions
/// p0[s] + j * d[s] (kFracBits fractional bits, always within the block's stored voxels).
struct Segment {
  const uint16_t* block;
  int64_t p0[2];
  int64_t d[2];
  int32_t k0, count;
  int32_t su, sv, sm;  // element strides of the in-plane axes and of the plane axis
};

/// Trilinear samples j = 0 .. count-1 at the local fixed-point positions p0[a] + j * d[a] along x, y, z (always
/// within the block's stored voxels; z lines are contiguous).
struct TriSegment {
  const uint16_t* block;
  int64_t p0[3];
  int64_t d[3];
  int64_t count;
  int32_t sx, sy;  // element strides of x and y (z: 1)
};

/// The reduction of a trilinear segment's samples with reducer R: plain scalar loop (the SIMD kernels' oracle).
template <class R>
typename R::Acc cast_tri_scalar(const TriSegment& s) {
  typename R::Acc acc = R::identity();
  for (int64_t j = 0; j < s.count; ++j) {
    int64_t p[3];
    for (int a = 0; a < 3; ++a) p[a] = s.p0[a] + j * s.d[a];
    const uint16_t* b = s.block + (p[0] >> kFracBits) * s.sx + (p[1] >> kFracBits) * s.sy + (p[2] >> kFracBits);
    const uint16_t v[2][2][2] = {{{b[0], b[1]}, {b[s.sy], b[s.sy + 1]}},
                                 {{b[s.sx], b[s.sx + 1]}, {b[s.sx + s.sy], b[s.sx + s.sy + 1]}}};
    R::add(acc, trilinear(v, weight_of(p[0]), weight_of(p[1]), weight_of(p[2])));
  }
  return acc;
}

/// Trilinear samples of the rows of one image column through one block, for views whose sample planes are vertical
/// (docs/geometry.md): sample j of every row lies at the same local x and y positions px + j dx, py + j dy (fixed
/// point), row r's at z position pv + r dv_row + j dv_plane. Rows ra[j]..rb[j] (of 0..rows-1) have sample j in the
/// block; groups of `group` rows span few enough z values for one window of the kernel (rows_per_tilt_group).
template <class Acc>
struct TriColumnJobT {
  const uint16_t* block;
  int32_t sx, sy;  // element strides of x and y (z lines have stride 1)
  int64_t px, py, dx, dy;
  int64_t pv, dv_row, dv_plane;
  int32_t count, rows, group;
  const int32_t* ra;
  const int32_t* rb;
  Acc* pixels;
  bool skip = false;
  uint16_t bound = 0;
  Prefetcher* prefetch = nullptr;
  int32_t prefetch_lines = 0;
};
using TriColumnJob = TriColumnJobT<uint16_t>;
using SumTriColumnJob = TriColumnJobT<SumCount>;

/// A trilinear column job with reducer R: plain scalar loop.
template <class R>
void cast_tri_column_scalar(const TriColumnJobT<typename R::Acc>& j) {
  for (int32_t r = 0; r < j.rows; ++r) {
    typename R::Acc acc = j.pixels[r];
    if constexpr (R::kSkips)
      if (j.skip && !R::may_change(j.bound, acc)) continue;
    for (int32_t k = 0; k < j.count; ++k) {
      if (r < j.ra[k] || r > j.rb[k]) continue;
      const int64_t x = j.px + k * j.dx, y = j.py + k * j.dy, z = j.pv + r * j.dv_row + k * j.dv_plane;
      const uint16_t* b = j.block + (x >> kFracBits) * j.sx + (y >> kFracBits) * j.sy + (z >> kFracBits);
      const uint16_t v[2][2][2] = {{{b[0], b[1]}, {b[j.sy], b[j.sy + 1]}},
                                   {{b[j.sx], b[j.sx + 1]}, {b[j.sx + j.sy], b[j.sx + j.sy + 1]}}};
      R::add(acc, trilinear(v, weight_of(x), weight_of(y), weight_of(z)));
    }
    j.pixels[r] = acc;
  }
}

/// What the column kernels share: the rows of one image column through one block, sampling on each plane
/// k0 + j the same two z lines (u = iu and iu + 1, u at the local fixed-point position pu + j du) with one u weight.
/// `Acc` is the reducer's per-pixel accumulator.
template <class Acc>
struct ColumnJobBase {
  const uint16_t* block;
  int32_t su, sm;     // element strides of the u axis and of the plane axis (z lines have stride 1)
  int64_t pu, du;     // local fixed-point u position on the first plane, and its step per plane
  int32_t k0, count;  // first local plane and number of planes
  int32_t rows;
  Acc* pixels;        // per row: the pixel's accumulator, which takes the samples
  bool skip = false;  // rows that samples within `bound` cannot change are left alone (Reducer::may_change)
  uint16_t bound = 0;
  Prefetcher* prefetch = nullptr;  // the next block's lines: about prefetch_lines of them, spread over the job
  int32_t prefetch_lines = 0;
};

/// Views whose image columns run along z with a fixed in-plane u (rotations about z, elevation 0): row r always
/// samples z index iv[r] with weight wv[r].
template <class Acc>
struct ColumnJobT : ColumnJobBase<Acc> {
  const int32_t* iv;  // per row: local z index (iv + 1 is the other neighbour)
  const float* wv;    // per row: z weight
};
using ColumnJob = ColumnJobT<uint16_t>;     // MIP and MinIP
using SumColumnJob = ColumnJobT<SumCount>;  // AIP

/// Views whose principal axis is x or y at any elevation: row r samples z at the local fixed-point position
/// pv + r dv_row + j dv_plane. Rows ra[j]..rb[j] (of 0..rows-1) have samples on plane j. Groups of `group` rows
/// span few enough z values for one window of the kernel (rows_per_tilt_group).
template <class Acc>
struct TiltJobT : ColumnJobBase<Acc> {
  int64_t pv, dv_row, dv_plane;
  int32_t group;
  const int32_t* ra;
  const int32_t* rb;
  // Instead of ra, rb: row r has a sample on plane j exactly when its local z position pv + r dv_row + j dv_plane
  // lies in [lo, hi] (lo's low 8 bits are 0), tested per lane by the SIMD kernels on the position >> 8 (lo8 = lo >> 8,
  // hi8 = hi >> 8, hi_low = hi & 255), exact while every row's z on every plane of the job is less than
  // 256 - (hi - lo) voxels below lo and 256 voxels above it (the test is modulo 256 voxels); they add the number of
  // samples to *counted. The rows may include some with no sample at all.
  bool lane_bounds = false;
  uint32_t lo8 = 0, hi8 = 0, hi_low = 255;
  int64_t* counted = nullptr;
};
using TiltJob = TiltJobT<uint16_t>;
using SumTiltJob = TiltJobT<SumCount>;

/// A tilted column job with reducer R: plain scalar loop.
template <class R>
void cast_tilt_scalar(const TiltJobT<typename R::Acc>& j) {
  for (int32_t r = 0; r < j.rows; ++r) {
    typename R::Acc acc = j.pixels[r];
    if constexpr (R::kSkips)
      if (j.skip && !R::may_change(j.bound, acc)) continue;
    int64_t pu = j.pu;
    for (int32_t k = 0; k < j.count; ++k, pu += j.du) {
      const int64_t pv = j.pv + r * j.dv_row + k * j.dv_plane;
      if (j.lane_bounds) {
        if (pv < int64_t(j.lo8) << 8 || pv > (int64_t(j.hi8) << 8 | j.hi_low)) continue;
        if (j.counted) ++*j.counted;
      } else if (r < j.ra[k] || r > j.rb[k]) {
        continue;
      }
      const uint16_t* p = j.block + (pu >> kFracBits) * j.su + int64_t(j.k0 + k) * j.sm + (pv >> kFracBits);
      R::add(acc, bilinear(p[0], p[j.su], p[1], p[j.su + 1], weight_of(pu), weight_of(pv)));
    }
    j.pixels[r] = acc;
  }
}

/// The reduction of a segment's samples with reducer R: plain scalar loop (the oracle of the SIMD kernels).
template <class R>
typename R::Acc cast_scalar(const Segment& s) {
  typename R::Acc acc = R::identity();
  for (int32_t j = 0; j < s.count; ++j) {
    const int64_t pu = s.p0[0] + j * s.d[0], pv = s.p0[1] + j * s.d[1];
    const int64_t iu = pu >> kFracBits, iv = pv >> kFracBits;
    const uint16_t* p = s.block + iu * s.su + iv * s.sv + int64_t(s.k0 + j) * s.sm;
    R::add(acc, bilinear(p[0], p[s.su], p[s.sv], p[s.su + s.sv], weight_of(pu), weight_of(pv)));
  }
  return acc;
}

/// A column job with reducer R: plain scalar loop.
template <class R>
void cast_column_scalar(const ColumnJobT<typename R::Acc>& j) {
  for (int32_t r = 0; r < j.rows; ++r) {
    typename R::Acc acc = j.pixels[r];
    if constexpr (R::kSkips)
      if (j.skip && !R::may_change(j.bound, acc)) continue;
    int64_t pu = j.pu;
    for (int32_t k = 0; k < j.count; ++k, pu += j.du) {
      const uint16_t* p = j.block + (pu >> kFracBits) * j.su + int64_t(j.k0 + k) * j.sm + j.iv[r];
      R::add(acc, bilinear(p[0], p[j.su], p[1], p[j.su + 1], weight_of(pu), j.wv[r]));
    }
    j.pixels[r] = acc;
  }
}

/// Views whose principal axis is z (steep views), one block at a time: the samples of image row i lie on planes
/// k0 + j, j = 0..count-1, at the local fixed-point positions base[2 i + s] + c ec[s] + j d[s] along x (s = 0) and
/// y (s = 1) for the columns ca[i count + j] <= c <= cb[i count + j] (counted from the footprint's first column;
/// none when ca > cb), each within the block's stored voxels. Row i's accumulators are pixels[i][0..cols-1].
template <class Acc>
struct SteepJobT {
  const uint16_t* block;
  int32_t edge;       // B + 1: the element strides of x, y and z are edge^2, edge and 1
  int32_t k0, count;  // local planes
  int32_t rows, cols;
  int64_t ec[2], d[2];
  const int64_t* base;
  const int32_t* ca;
  const int32_t* cb;
  Acc* const* pixels;
  Prefetcher* prefetch = nullptr;  // the next block's lines, spread over the job
};
using SteepJob = SteepJobT<uint16_t>;
using SumSteepJob = SteepJobT<SumCount>;

/// A steep job with reducer R: plain scalar loop.
template <class R>
void cast_steep_scalar(const SteepJobT<typename R::Acc>& j) {
  const int64_t E = j.edge;
  for (int32_t i = 0; i < j.rows; ++i)
    for (int32_t k = 0; k < j.count; ++k)
      for (int32_t c = j.ca[size_t(i) * size_t(j.count) + size_t(k)];
           c <= j.cb[size_t(i) * size_t(j.count) + size_t(k)]; ++c) {
        const int64_t pu = j.base[2 * i] + c * j.ec[0] + k * j.d[0], pv = j.base[2 * i + 1] + c * j.ec[1] + k * j.d[1];
        const uint16_t* p = j.block + ((pu >> kFracBits) * E + (pv >> kFracBits)) * E + (j.k0 + k);
        R::add(j.pixels[i][c], bilinear(p[0], p[E * E], p[E], p[E * E + E], weight_of(pu), weight_of(pv)));
      }
}

/// A SIMD target of the kernels (an index into the dispatch tables), chosen per engine: no process-wide state.
struct SimdTarget {
  size_t index = 0;
};
/// The best target this machine supports.
SimdTarget best_simd_target();
/// The target of that name (one of simd_targets()); "" is the best. Throws Error naming the simd target.
SimdTarget simd_target_named(const std::string& name);

/// One reducer's kernels, one entry per job type: the SIMD kernels of a target (kernel.cpp) or their scalar oracles
/// above (scalar_kernels), bit for bit the same.
template <class R>
struct KernelsOf {
  using Acc = typename R::Acc;
  Acc (*ray)(const Segment&);     // the accumulator of a segment's samples (count >= 1)
  Acc (*tri)(const TriSegment&);  // the same for trilinear samples (at most 65536 of them)
  void (*column)(const ColumnJobT<Acc>&);
  void (*tilt)(const TiltJobT<Acc>&);
  void (*tri_column)(const TriColumnJobT<Acc>&);
  void (*steep)(const SteepJobT<Acc>&);  // SIMD: blocks of edge 7 or more (TargetTraits::steep: a SIMD kernel)
  void (*compose)(const Acc* src, Acc* dst, size_t n);  // dst[i] = merge(dst[i], src[i]) for i < n
};

/// What a target's kernels say of themselves.
struct TargetTraits {
  const char* name;                         // "AVX3", "AVX2", ...
  int32_t lanes;                            // float lanes of the column kernels
  bool steep;                               // the steep kernels are SIMD (else their scalar loop)
  int32_t (*rows_per_tilt_group)(int64_t);  // the most rows of a tilted column group, dv_row apart, that fit the
                                            // kernels' window on every plane
};

/// A target's kernels for every reducer.
struct KernelSet {
  KernelsOf<MaxReducer> max;
  KernelsOf<MinReducer> min;
  KernelsOf<MeanReducer> mean;
  TargetTraits traits;
  template <class R>
  const KernelsOf<R>& of() const {
    if constexpr (std::is_same_v<R, MaxReducer>)
      return max;
    else if constexpr (std::is_same_v<R, MinReducer>)
      return min;
    else
      return mean;
  }
};
const KernelSet& kernel_set(SimdTarget t);

/// Reducer R's SIMD kernels on target t.
template <class R>
const KernelsOf<R>& simd_kernels(SimdTarget t) {
  return kernel_set(t).template of<R>();
}

/// Reducer R's scalar oracles as a kernel table.
template <class R>
const KernelsOf<R>& scalar_kernels() {
  static const KernelsOf<R> k{&cast_scalar<R>,
                              &cast_tri_scalar<R>,
                              &cast_column_scalar<R>,
                              &cast_tilt_scalar<R>,
                              &cast_tri_column_scalar<R>,
                              &cast_steep_scalar<R>,
                              [](const typename R::Acc* src, typename R::Acc* dst, size_t n) {
                                for (size_t i = 0; i < n; ++i) R::merge(dst[i], src[i]);
                              }};
  return k;
}

inline bool steep_simd_supported(SimdTarget t) { return kernel_set(t).traits.steep; }
inline int32_t rows_per_tilt_group(SimdTarget t, int64_t dv_row) {
  return kernel_set(t).traits.rows_per_tilt_group(dv_row);
}
inline int32_t column_lanes(SimdTarget t) { return kernel_set(t).traits.lanes; }
inline std::string simd_target_name(SimdTarget t) { return kernel_set(t).traits.name; }

MIPCAST_INTERNAL_END
}  // namespace mipcast
