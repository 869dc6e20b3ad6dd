#pragma once
// Internal: the projection operator as one policy. Every layer that turns samples into pixels (the reference
// renderer, the block traversal, the kernels, the composition of partial images and the halfway exchange)
// takes a Reducer as a template parameter and asks it, instead of assuming max.
//
// A Reducer has a per-pixel accumulator `Acc` whose `identity()` means "no sample yet", so that partial images
// from different blocks, threads or machines compose by `compose` in any order. `finish` turns an accumulator
// into the pixel value; a pixel with no sample gets `no_sample` of the volume's range (docs/geometry.md).
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "mipcast/projection.hpp"
#include "mipcast/renderer.hpp"

namespace mipcast {

/// The kernels' reduction over the samples of one run (the SIMD code switches on it).
enum class Op { Max, Min, Sum };

/// The raw (biased) range of the volume, which `finish` needs.
struct VolumeRange {
  uint16_t min = 0, max = 0;
  int32_t bias = 0;  // raw = value + bias
};

/// MIP (Op::Max: the largest sample) and MinIP (Op::Min: the smallest). Skipping compares a block's max (MIP)
/// or min (MinIP) with the pixels of its footprint.
template <Op kOpOf>
struct ExtremumReducer {
  static constexpr bool kMax = kOpOf == Op::Max;
  static constexpr Mode kMode = kMax ? Mode::Mip : Mode::MinIp;
  static constexpr Op kOp = kOpOf;
  static constexpr bool kSkips = true;     // a block bound can prove that a block changes no pixel
  static constexpr bool kExchange = true;  // partial images may be taken into each other mid-frame
  using Acc = uint16_t;
  static constexpr Acc identity() { return kMax ? 0 : 65535; }
  static Acc better(Acc a, Acc b) { return kMax ? std::max(a, b) : std::min(a, b); }
  static void add(Acc& a, uint16_t sample) { a = better(a, sample); }
  static void merge(Acc& a, Acc b) { a = better(a, b); }
  /// The bound of a block's samples that skipping compares with.
  static uint16_t bound(uint16_t block_min, uint16_t block_max) { return kMax ? block_max : block_min; }
  /// Whether samples within `bound` can change accumulator a.
  static bool may_change(uint16_t bound, Acc a) { return kMax ? bound > a : bound < a; }
  /// The accumulator at which no block can change the final pixel any more (the value `finish` gives no sample).
  static Acc settled(const VolumeRange& r) { return kMax ? r.min : r.max; }
  static uint16_t finish(Acc a, const VolumeRange& r) { return better(a, settled(r)); }
  /// Where a partial image keeps this reducer's accumulators.
  static std::vector<Acc>& accumulators(PartialImage& p) { return p.extreme; }
  static const std::vector<Acc>& accumulators(const PartialImage& p) { return p.extreme; }
};
using MaxReducer = ExtremumReducer<Op::Max>;
using MinReducer = ExtremumReducer<Op::Min>;

/// AIP: the mean of the samples, exact (integer sum and count), rounded half away from zero to the volume's
/// values. No skipping and no exchange (a sum counts every sample once).
struct MeanReducer {
  static constexpr Mode kMode = Mode::Aip;
  static constexpr Op kOp = Op::Sum;
  static constexpr bool kSkips = false;
  static constexpr bool kExchange = false;
  using Acc = SumCount;
  static constexpr Acc identity() { return {}; }
  static void add(Acc& a, uint16_t sample) {
    a.sum += sample;
    ++a.count;
  }
  static void merge(Acc& a, const Acc& b) {
    a.sum += b.sum;
    a.count += b.count;
  }
  static uint16_t finish(const Acc& a, const VolumeRange& r) {
    if (a.count == 0) return r.min;
    // Mean of the values (raw - bias), rounded half away from zero, then back to raw.
    const int64_t n = int64_t(a.count), s = int64_t(a.sum) - int64_t(r.bias) * n;
    const int64_t q = (2 * std::llabs(s) + n) / (2 * n);
    return uint16_t((s < 0 ? -q : q) + r.bias);
  }
  static std::vector<Acc>& accumulators(PartialImage& p) { return p.sums; }
  static const std::vector<Acc>& accumulators(const PartialImage& p) { return p.sums; }
};

/// Calls f with the reducer of mode m (a value of that type).
template <class F>
decltype(auto) with_reducer(Mode m, F&& f) {
  switch (m) {
    case Mode::MinIp:
      return f(MinReducer{});
    case Mode::Aip:
      return f(MeanReducer{});
    case Mode::Mip:
      break;
  }
  return f(MaxReducer{});
}

}  // namespace mipcast
