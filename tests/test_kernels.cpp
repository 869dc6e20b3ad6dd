// The SIMD kernels of src/render/kernel.cpp against their scalar oracles (src/render/segment.hpp) on every target,
// bit for bit: random jobs over random blocks (edges 4..64; values over the whole 16-bit range, in a narrow range, or
// only the range's ends), positions on, just above and just below cell borders and at the largest a block allows,
// counts that end on and off the vector lengths, pre-filled accumulators, every reducer.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstdlib>
#include <iterator>
#include <random>
#include <string>
#include <tuple>
#include <type_traits>
#include <vector>

#include "mipcast/geometry.hpp"
#include "mipcast/sampling.hpp"
#include "mipcast/schedule.hpp"
#include "src/render/reducer.hpp"
#include "src/render/segment.hpp"

using namespace mipcast;

namespace {

using Rng = std::mt19937_64;

constexpr int64_t kOne = int64_t(1) << kFracBits;                   // one voxel
constexpr int64_t kStep = int64_t(1) << (kFracBits - kWeightBits);  // the least fraction with a weight of its own

struct Target {
  std::string name;
  SimdTarget t;
};

// Every target the kernels were built for that this machine runs.
std::vector<Target> targets() {
  std::vector<Target> out;
  for (const std::string& name : simd_targets()) out.push_back({name, simd_target_named(name)});
  return out;
}

template <class R>
const char* reducer_name() {
  return R::kOp == Op::Max ? "MaxReducer" : R::kOp == Op::Min ? "MinReducer" : "MeanReducer";
}

std::string where(const Target& t, const std::string& kernel, const char* reducer, int job) {
  return t.name + " " + kernel + " " + reducer + " job " + std::to_string(job);
}

// A random integer in [lo, hi].
int64_t between(Rng& rng, int64_t lo, int64_t hi) { return lo + int64_t(rng() % uint64_t(hi - lo + 1)); }

// A block of edge B + 1 (z fastest, then y, then x) at a random element offset in its buffer, followed by as much
// padding as the bricks have (a weight-0 neighbour past the block and whole vectors of a z line are read from it).
struct Block {
  int B = 0;
  std::vector<uint16_t> buffer;
  const uint16_t* voxels = nullptr;
  uint16_t min = 0, max = 0;  // of its (B + 1)^3 voxels
};

// Blocks of the smallest edges, those around the vector lengths, the default and the largest tested, and a few random
// ones, at least `least`; each with values over the whole range, in a narrow range (many ties), and of the range's
// ends only. The padding holds random values.
std::vector<Block> make_blocks(Rng& rng, int least) {
  std::vector<int> edges = {4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 47, 48, 63, 64};
  for (int i = 0; i < 3; ++i) edges.push_back(int(between(rng, 4, 64)));
  std::vector<Block> out;
  for (int B : edges) {
    if (B < least) continue;
    for (int kind = 0; kind < 3; ++kind) {
      Block b;
      b.B = B;
      const size_t E = size_t(B) + 1, n = E * E * E, offset = size_t(rng() % 8);
      b.buffer.resize(offset + n + 2 * E * E + 256);
      for (uint16_t& v : b.buffer) v = uint16_t(rng());
      uint16_t* voxels = b.buffer.data() + offset;
      const uint16_t low = uint16_t(rng() % 65000), width = uint16_t(1 + rng() % 64);
      const uint16_t ends[] = {0, 1, 65534, 65535};
      for (size_t i = 0; i < n; ++i) {
        if (kind == 1) voxels[i] = uint16_t(low + rng() % width);
        if (kind == 2) voxels[i] = ends[rng() % 4];
      }
      b.voxels = voxels;
      b.min = *std::min_element(voxels, voxels + n);
      b.max = *std::max_element(voxels, voxels + n);
      out.push_back(std::move(b));
    }
  }
  return out;
}

// The largest in-plane position of a block's samples along one axis: just below B (a sample reads voxels i and i + 1),
// or, in the last block along the axis, B itself (the engine's last cells end on the last voxel, whose neighbour past
// the block has weight 0).
int64_t top_of(Rng& rng, int B) { return rng() % 3 == 0 ? int64_t(B) * kOne : int64_t(B) * kOne - 1; }

// A fraction of a voxel: a cell border, one unit or one weight step above or below it, a half, or any.
int64_t fraction(Rng& rng) {
  switch (rng() % 10) {
    case 0:
    case 1:
      return 0;
    case 2:
      return 1;
    case 3:
      return kOne - 1;
    case 4:
      return kStep - 1;  // the largest of weight 0
    case 5:
      return kStep;
    case 6:
      return kOne - kStep;  // the least of the largest weight
    case 7:
      return kOne / 2;
    default:
      return int64_t(rng() % uint64_t(kOne));
  }
}

// A step between positions: none, whole voxels (every position keeps its fraction), eighths, weight steps, a few units
// (fractions creep over a border), a voxel give or take a few units, a small one, or any up to a voxel and a half.
int64_t step(Rng& rng) {
  const int64_t sign = rng() % 2 ? 1 : -1;
  switch (rng() % 9) {
    case 0:
      return 0;
    case 1:
      return sign * between(rng, 1, 3) * kOne;
    case 2:
      return sign * between(rng, 1, 7) * (kOne / 8);
    case 3:
      return sign * between(rng, 1, 3) * kStep;
    case 4:
      return sign * between(rng, 1, 3);
    case 5:
      return sign * (kOne + between(rng, -2, 2));
    case 6:
      return sign * between(rng, 0, kOne / 16);
    default:
      return sign * between(rng, 0, 3 * kOne / 2);
  }
}

// How many of `count` positions p0 + j d fit in [0, top].
int32_t fit(int32_t count, int64_t d, int64_t top) {
  return d == 0 ? count : int32_t(std::min<int64_t>(count, top / std::abs(d) + 1));
}

// The first of `count` positions p0 + j d in [0, top] (count as fit gives): one that puts a position on 0 or on top,
// or a random cell's with a random fraction.
int64_t start(Rng& rng, int64_t d, int32_t count, int64_t top) {
  const int64_t span = d * (count - 1), lo = std::max<int64_t>(0, -span), hi = top - std::max<int64_t>(0, span);
  switch (rng() % 5) {
    case 0:
      return hi;
    case 1:
      return lo;
    default:
      return std::clamp(between(rng, lo >> kFracBits, hi >> kFracBits) * kOne + fraction(rng), lo, hi);
  }
}

// A count in 1..most: around the vector lengths (4, 8 and 16 lanes) or any.
int32_t count_of(Rng& rng, int32_t most) {
  static const int32_t kNear[] = {1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33};
  if (rng() % 2 == 0) {
    const int32_t c = kNear[rng() % std::size(kNear)];
    if (c <= most) return c;
  }
  return int32_t(between(rng, 1, most));
}

// The first of `count` planes of a block of edge B + 1: any, or the one that ends on the last stored plane.
int32_t first_plane(Rng& rng, int B, int32_t count) {
  return rng() % 4 == 0 ? B + 1 - count : int32_t(between(rng, 0, B + 1 - count));
}

// A skipping reducer's bound of a block's samples: its extreme voxel, or one further out.
template <class R>
uint16_t bound_of(Rng& rng, const Block& b) {
  const int64_t slack = rng() % 2 ? 0 : between(rng, 0, 300);
  return uint16_t(std::clamp<int64_t>(R::kOp == Op::Min ? b.min - slack : b.max + slack, 0, 65535));
}

// Accumulators of reducer R: (Max, Min) the identity, any, next to `bound` (just able or unable to change) or settled
// (no sample within the bound changes them), one kind for all or mixed; (Mean) the identity or any sum and count.
template <class R>
std::vector<typename R::Acc> accumulators(Rng& rng, size_t n, uint16_t bound) {
  std::vector<typename R::Acc> out(n);
  if constexpr (R::kOp == Op::Sum) {
    for (SumCount& a : out)
      if (rng() % 4) a = {rng() % (uint64_t(1) << 40), rng() % (uint64_t(1) << 24)};
  } else {
    const uint64_t kind = rng() % 5;  // 4: mixed
    for (uint16_t& a : out) {
      switch (kind < 4 ? kind : rng() % 4) {
        case 0:
          a = R::identity();
          break;
        case 1:
          a = uint16_t(rng());
          break;
        case 2:
          a = uint16_t(std::clamp<int64_t>(int64_t(bound) + between(rng, -2, 2), 0, 65535));
          break;
        default:
          a = uint16_t(R::kOp == Op::Max ? between(rng, bound, 65535) : between(rng, 0, bound));
      }
    }
  }
  return out;
}

bool same(uint16_t a, uint16_t b) { return a == b; }
bool same(const SumCount& a, const SumCount& b) { return a.sum == b.sum && a.count == b.count; }
std::string show(uint16_t a) { return std::to_string(a); }
std::string show(const SumCount& a) { return std::to_string(a.sum) + " / " + std::to_string(a.count); }

template <class R>
void oracle(const ColumnJobT<typename R::Acc>& j) {
  cast_column_scalar<R>(j);
}
template <class R>
void oracle(const SteepJobT<typename R::Acc>& j) {
  cast_steep_scalar<R>(j);
}
template <class R>
void kernel(SimdTarget t, const ColumnJobT<typename R::Acc>& j) {
  simd_kernels<R>(t).column(j);
}
template <class R>
void kernel(SimdTarget t, const SteepJobT<typename R::Acc>& j) {
  simd_kernels<R>(t).steep(j);
}

// Runs the job make(accumulators, bound) with each reducer through its oracle and each target's kernel, each from a
// copy of the same random accumulators (`size` of them: the job's and those around them), with a skipping reducer's
// bound of block b, and expects every accumulator to come out the same.
template <class Make>
void expect_kernels_match(Rng& rng, const Block& b, const std::vector<Target>& ts, const std::string& name, int job,
                          size_t size, Make make) {
  auto with = [&](auto reducer) {
    using R = decltype(reducer);
    uint16_t bound = 0;
    if constexpr (R::kSkips) bound = bound_of<R>(rng, b);
    const std::vector<typename R::Acc> init = accumulators<R>(rng, size, bound);
    std::vector<typename R::Acc> want = init;
    oracle<R>(make(want.data(), bound));
    for (const Target& t : ts) {
      std::vector<typename R::Acc> got = init;
      kernel<R>(t.t, make(got.data(), bound));
      for (size_t i = 0; i < want.size(); ++i)
        if (!same(got[i], want[i])) {
          ADD_FAILURE() << where(t, name, reducer_name<R>(), job) << ": accumulator " << i << " is " << show(got[i])
                        << ", the oracle's " << show(want[i]);
          return;
        }
    }
  };
  with(MaxReducer{});
  with(MinReducer{});
  with(MeanReducer{});
}

}  // namespace

// The ray kernels (KernelsOf::ray) against cast_scalar: segments in any of the six axis orders, with in-plane steps or
// without (CastStraight where the planes run along z, the gathering CastRay elsewhere); a sum paired with the count.
TEST(Kernels, RayKernelsMatchTheirOracleOnEveryTarget) {
  Rng rng(2701);
  const std::vector<Block> blocks = make_blocks(rng, 4);
  const std::vector<Target> ts = targets();
  const char* const kPaths[] = {"ray (CastStraight)", "ray (CastRay, u pairs)", "ray (CastRay, v pairs)",
                                "ray (CastRay, four gathers)"};
  int paths[4] = {};
  constexpr int kJobs = 10000;
  for (int n = 0; n < kJobs; ++n) {
    const Block& b = blocks[rng() % blocks.size()];
    const int32_t E = b.B + 1;
    int32_t stride[3] = {E * E, E, 1};
    std::shuffle(std::begin(stride), std::end(stride), rng);
    Segment s{};
    s.block = b.voxels;
    s.su = stride[0];
    s.sv = stride[1];
    s.sm = stride[2];
    const bool fixed = rng() % 2 == 0;  // the same in-plane position on every plane
    int32_t count = count_of(rng, E);
    int64_t top[2];
    for (int a = 0; a < 2; ++a) {
      top[a] = top_of(rng, b.B);
      s.d[a] = fixed ? 0 : step(rng);
      count = fit(count, s.d[a], top[a]);
    }
    s.count = count;
    s.k0 = first_plane(rng, b.B, count);
    for (int a = 0; a < 2; ++a) s.p0[a] = start(rng, s.d[a], count, top[a]);
    const int path = s.d[0] == 0 && s.d[1] == 0 && s.sm == 1 ? 0 : s.su == 1 ? 1 : s.sv == 1 ? 2 : 3;
    ++paths[path];
    const uint16_t max = cast_scalar<MaxReducer>(s), min = cast_scalar<MinReducer>(s);
    const SumCount sum = cast_scalar<MeanReducer>(s);
    ASSERT_EQ(sum.count, uint64_t(count)) << "job " << n;
    for (const Target& t : ts) {
      ASSERT_EQ(simd_kernels<MaxReducer>(t.t).ray(s), max) << where(t, kPaths[path], "MaxReducer", n);
      ASSERT_EQ(simd_kernels<MinReducer>(t.t).ray(s), min) << where(t, kPaths[path], "MinReducer", n);
      const SumCount got = simd_kernels<MeanReducer>(t.t).ray(s);
      ASSERT_EQ(got.sum, sum.sum) << where(t, kPaths[path], "MeanReducer", n);
      ASSERT_EQ(got.count, sum.count) << where(t, kPaths[path], "MeanReducer", n);
    }
  }
  for (int p = 0; p < 4; ++p) EXPECT_GT(paths[p], kJobs / 10) << kPaths[p];
}

// The column kernels (CastColumn) against cast_column_scalar: planes along x or y, rows whose z indices span less than
// a vector, less than two vectors, or more (the kernel's plain loop), evenly spaced up or down the column or anywhere,
// with and without skipping, pre-filled accumulators, and accumulators past the job's rows that must stay untouched.
TEST(Kernels, ColumnKernelsMatchTheirOracleOnEveryTarget) {
  Rng rng(2702);
  const std::vector<Block> blocks = make_blocks(rng, 4);
  const std::vector<Target> ts = targets();
  std::vector<std::array<int, 3>> windows(ts.size());  // per target, groups of rows by their z span
  uint64_t samples = 0, skipping = 0;
  constexpr int kJobs = 4000;
  for (int n = 0; n < kJobs; ++n) {
    const Block& b = blocks[rng() % blocks.size()];
    const int32_t E = b.B + 1;
    const bool x_planes = rng() % 2 == 0;
    const int64_t utop = top_of(rng, b.B), vtop = top_of(rng, b.B);
    int32_t count = count_of(rng, E);
    const int64_t du = step(rng);
    count = fit(count, du, utop);
    const int32_t k0 = first_plane(rng, b.B, count);
    const int64_t pu = start(rng, du, count, utop);
    int32_t rows = count_of(rng, 100);
    const int64_t dv = step(rng);
    rows = fit(rows, dv, vtop);
    const bool anywhere = rng() % 4 == 0;
    const int64_t v0 = start(rng, dv, rows, vtop);
    std::vector<int32_t> iv(static_cast<size_t>(rows));
    std::vector<float> wv(static_cast<size_t>(rows));
    for (int32_t r = 0; r < rows; ++r) {
      const int64_t pv = anywhere ? start(rng, 0, 1, vtop) : v0 + r * dv;
      iv[size_t(r)] = int32_t(pv >> kFracBits);
      wv[size_t(r)] = weight_of(pv);
    }
    for (size_t i = 0; i < ts.size(); ++i) {
      const int32_t N = column_lanes(ts[i].t);
      for (int32_t r0 = 0; r0 < rows; r0 += N) {
        const auto [lo, hi] = std::minmax_element(iv.begin() + r0, iv.begin() + std::min(rows, r0 + N));
        const int32_t span = *hi + 1 - *lo;
        ++windows[i][span < N ? 0 : span < 2 * N ? 1 : 2];
      }
    }
    const bool skip = rng() % 2 == 0, prefetch = rng() % 2 == 0;
    const int32_t prefetch_lines = int32_t(rng() % 400);
    samples += uint64_t(rows) * uint64_t(count);
    skipping += skip;
    Prefetcher pf;
    auto job = [&](auto* pixels, uint16_t bound) {
      ColumnJobT<std::remove_pointer_t<decltype(pixels)>> j{};
      j.block = b.voxels;
      j.su = x_planes ? E : E * E;
      j.sm = x_planes ? E * E : E;
      j.pu = pu;
      j.du = du;
      j.k0 = k0;
      j.count = count;
      j.rows = rows;
      j.pixels = pixels;
      j.skip = skip;
      j.bound = bound;
      pf.start(b.voxels, size_t(E) * size_t(E) * size_t(E));
      j.prefetch = prefetch ? &pf : nullptr;
      j.prefetch_lines = prefetch_lines;
      j.iv = iv.data();
      j.wv = wv.data();
      return j;
    };
    expect_kernels_match(rng, b, ts, "column (CastColumn)", n, size_t(rows) + 16, job);
    if (HasFailure()) return;
  }
  EXPECT_GT(samples, uint64_t(kJobs) * 100);
  EXPECT_GT(skipping, uint64_t(kJobs / 3));
  for (size_t i = 0; i < ts.size(); ++i) {
    if (column_lanes(ts[i].t) == 1) continue;  // one lane: every group is one row
    for (int w = 0; w < 3; ++w) EXPECT_GT(windows[i][size_t(w)], kJobs / 10) << ts[i].name << " window " << w;
  }
}

// The steep kernels (CastSteep) against cast_steep_scalar on the targets that have it: blocks of edge 7 and more,
// chunks of planes, per row and plane the columns whose samples lie in the block, part of them or none (ca > cb),
// pre-filled accumulators, rows of accumulators with gaps between them that must stay untouched.
TEST(Kernels, SteepKernelsMatchTheirOracleOnEveryTarget) {
  Rng rng(2703);
  const std::vector<Block> blocks = make_blocks(rng, 7);
  std::vector<Target> ts;
  for (const Target& t : targets())
    if (steep_simd_supported(t.t)) ts.push_back(t);
  ASSERT_FALSE(ts.empty());
  uint64_t samples = 0, empty = 0;
  constexpr int kJobs = 3000;
  for (int n = 0; n < kJobs; ++n) {
    const Block& b = blocks[rng() % blocks.size()];
    const int32_t E = b.B + 1;
    int32_t count = count_of(rng, E);
    int64_t top[2], d[2], ec[2];
    for (int s = 0; s < 2; ++s) {
      top[s] = top_of(rng, b.B);
      d[s] = step(rng);
      ec[s] = step(rng);
      count = fit(count, d[s], top[s]);
    }
    const int32_t k0 = first_plane(rng, b.B, count);
    const int32_t rows = int32_t(between(rng, 1, 10)), cols = count_of(rng, 70);
    const int32_t stride = cols + int32_t(rng() % 3);  // 0..2 accumulators between rows
    // Each row has a column whose positions lie in the block on every plane.
    std::vector<int64_t> base(2 * size_t(rows));
    for (int32_t i = 0; i < rows; ++i) {
      const int64_t c = between(rng, 0, cols - 1);
      for (int s = 0; s < 2; ++s) base[2 * size_t(i) + size_t(s)] = start(rng, d[s], count, top[s]) - c * ec[s];
    }
    std::vector<int32_t> ca(size_t(rows) * size_t(count)), cb(ca.size());
    for (int32_t i = 0; i < rows; ++i)
      for (int32_t k = 0; k < count; ++k) {
        int32_t first = cols, last = -1;  // the columns in the block: an interval
        for (int32_t c = 0; c < cols; ++c) {
          bool in = true;
          for (int s = 0; s < 2; ++s) {
            const int64_t p = base[2 * size_t(i) + size_t(s)] + c * ec[s] + k * d[s];
            in = in && p >= 0 && p <= top[s];
          }
          if (in) first = std::min(first, c), last = c;
        }
        const size_t at = size_t(i) * size_t(count) + size_t(k);
        switch (rng() % 6) {
          case 0:  // none
            ca[at] = int32_t(between(rng, 0, cols));
            cb[at] = ca[at] - int32_t(between(rng, 1, 3));
            break;
          case 1:  // part
            if (first <= last) {
              first = int32_t(between(rng, first, last));
              last = int32_t(between(rng, first, last));
            }
            [[fallthrough]];
          default:
            ca[at] = first;
            cb[at] = last;
        }
        if (ca[at] > cb[at])
          ++empty;
        else
          samples += uint64_t(cb[at] - ca[at] + 1);
      }
    const bool prefetch = rng() % 2 == 0;
    std::tuple<std::vector<uint16_t*>, std::vector<SumCount*>> rows_at;  // the job's row pointers, per accumulator
    Prefetcher pf;
    auto job = [&](auto* acc, uint16_t) {
      using Acc = std::remove_pointer_t<decltype(acc)>;
      std::vector<Acc*>& at = std::get<std::vector<Acc*>>(rows_at);
      at.resize(static_cast<size_t>(rows));
      for (int32_t i = 0; i < rows; ++i) at[size_t(i)] = acc + size_t(i) * size_t(stride);
      SteepJobT<Acc> j{};
      j.block = b.voxels;
      j.edge = E;
      j.k0 = k0;
      j.count = count;
      j.rows = rows;
      j.cols = cols;
      for (int s = 0; s < 2; ++s) j.ec[s] = ec[s], j.d[s] = d[s];
      j.base = base.data();
      j.ca = ca.data();
      j.cb = cb.data();
      j.pixels = at.data();
      pf.start(b.voxels, size_t(E) * size_t(E) * size_t(E));
      j.prefetch = prefetch ? &pf : nullptr;
      return j;
    };
    expect_kernels_match(rng, b, ts, "steep (CastSteep)", n, size_t(rows) * size_t(stride) + 16, job);
    if (HasFailure()) return;
  }
  EXPECT_GT(samples, uint64_t(kJobs) * 100);
  EXPECT_GT(empty, uint64_t(kJobs));
}

// The MIP and MinIP compose kernels (MaxInto, MinInto) against their loop: lengths 0..300 from any element offset of
// the source and of the output, values over the whole range or a narrow one; the output around the run stays untouched.
TEST(Kernels, MaxIntoAndMinIntoMatchTheirLoopOnEveryTarget) {
  Rng rng(2704);
  const std::vector<Target> ts = targets();
  for (int n = 0; n < 3000; ++n) {
    const size_t len = size_t(rng() % 301), from = size_t(rng() % 32), to = size_t(rng() % 32);
    const bool narrow = rng() % 2 == 0;
    const uint16_t low = uint16_t(rng());
    auto value = [&] { return narrow ? uint16_t(low + rng() % 4) : uint16_t(rng()); };
    std::vector<uint16_t> src(from + len + 32), out(to + len + 32);
    std::generate(src.begin(), src.end(), value);
    std::generate(out.begin(), out.end(), value);
    for (const bool max : {true, false}) {
      std::vector<uint16_t> want = out;
      for (size_t i = 0; i < len; ++i)
        want[to + i] = max ? std::max(want[to + i], src[from + i]) : std::min(want[to + i], src[from + i]);
      for (const Target& t : ts) {
        std::vector<uint16_t> got = out;
        (max ? simd_kernels<MaxReducer>(t.t).compose : simd_kernels<MinReducer>(t.t).compose)(src.data() + from,
                                                                                              got.data() + to, len);
        ASSERT_EQ(got, want) << where(t, max ? "compose (MaxInto)" : "compose (MinInto)",
                                      max ? "MaxReducer" : "MinReducer", n)
                             << " length " << len;
      }
    }
  }
}
