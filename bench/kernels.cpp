// Google Benchmark microbenchmarks of the sampling kernels, per SIMD target this machine supports, with the
// block in cache: samples per second for the column kernel (rotations about z), the gather kernel (tilted
// and top views), the straight-ray kernel (views along z), the steep kernel (block jobs of steep views), the trilinear
// column and gather kernels, and their scalar oracles; and bricking: bytes of 16-bit volume per second into blocks, on
// one core and on all.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "mipcast/volume.hpp"
#include "src/render/engine.hpp"
#include "src/render/segment.hpp"
#include "src/render/vrt.hpp"

using namespace mipcast;

namespace {

// The MIP kernels of a target, or their scalar oracles ("scalar").
const KernelsOf<MaxReducer>& kernels_named(const std::string& target) {
  return target == "scalar" ? scalar_kernels<MaxReducer>() : simd_kernels<MaxReducer>(simd_target_named(target));
}

constexpr int kB = 48, kE = kB + 1;

const BrickedVolume& bricks() {
  static const BrickedVolume bv = BrickedVolume::build(make_phantom({kE, kE, kE}), kB);
  return bv;
}

// A block's worth of column jobs as a rotation about z at 30 degrees makes them: 48 planes, 30 rows
// 1.6 z voxels apart, u stepping 0.58 voxels per plane.
struct Columns {
  std::vector<int32_t> iv;
  std::vector<float> wv;
  std::vector<uint16_t> px;
  ColumnJob job{};
  Columns() {
    const int rows = 30;
    for (int r = 0; r < rows; ++r) {
      const double z = 0.3 + 1.6 * r;
      iv.push_back(int32_t(z));
      wv.push_back(float(z - std::floor(z)));
    }
    px.assign(rows, 0);
    job.block = bricks().data.data();
    job.su = kE;
    job.sm = kE * kE;
    job.du = int64_t(0.58 * 4294967296.0);
    job.k0 = 0;
    job.count = kB - 1;
    job.rows = rows;
    job.iv = iv.data();
    job.wv = wv.data();
    job.pixels = px.data();
  }
};

void column(benchmark::State& state, const std::string& target) {
  const KernelsOf<MaxReducer>& k = kernels_named(target);
  Columns c;
  int64_t samples = 0;
  for (auto _ : state) {
    for (int col = 0; col < 20; ++col) {
      c.job.pu = int64_t(0.37 * col * 4294967296.0) % (int64_t(18) << 32);
      std::fill(c.px.begin(), c.px.end(), 0);
      k.column(c.job);
      benchmark::DoNotOptimize(c.px.data());
      samples += int64_t(c.job.rows) * c.job.count;
    }
  }
  state.counters["samples/s"] = benchmark::Counter(double(samples), benchmark::Counter::kIsRate);
  state.SetLabel(target);
}

// A block's worth of tilted column jobs as a rotation about z at 30 degrees and elevation 30 makes them: 48
// planes, 30 rows 1.4 z voxels apart, z moving 0.09 voxels and u 0.58 voxels per plane. lanes: which rows have
// samples tested on the lanes' positions (TiltJob::lane_bounds, the engine's choice without a slab), else taken from
// row intervals per plane.
void tilted(benchmark::State& state, const std::string& target, bool lanes) {
  const KernelsOf<MaxReducer>& k = kernels_named(target);
  const int rows = 30;
  std::vector<uint16_t> px(rows, 0);
  std::vector<int32_t> ra(kB - 1, 0), rb(kB - 1, rows - 1);
  TiltJob job{};
  job.block = bricks().data.data();
  job.su = kE;
  job.sm = kE * kE;
  job.du = int64_t(0.58 * 4294967296.0);
  job.pv = int64_t(0.3 * 4294967296.0);
  job.dv_row = int64_t(1.4 * 4294967296.0);
  job.dv_plane = int64_t(0.36 * 4294967296.0) / 4;
  job.k0 = 0;
  job.count = kB - 1;
  job.rows = rows;
  job.group = rows_per_tilt_group(simd_target_named(target == "scalar" ? "" : target), job.dv_row);
  job.ra = ra.data();
  job.rb = rb.data();
  job.pixels = px.data();
  int64_t counted = 0;
  if (lanes) {
    const int64_t hi = (int64_t(kB) << 32) - 1;  // a whole block's z cells
    job.lane_bounds = true;
    job.lo8 = 0;
    job.hi8 = uint32_t(hi >> 8);
    job.hi_low = uint32_t(hi & 255);
    job.counted = &counted;
  }
  int64_t samples = 0;
  for (auto _ : state) {
    for (int col = 0; col < 20; ++col) {
      job.pu = int64_t(0.37 * col * 4294967296.0) % (int64_t(18) << 32);
      std::fill(px.begin(), px.end(), 0);
      k.tilt(job);
      benchmark::DoNotOptimize(px.data());
      samples += int64_t(job.rows) * job.count;
    }
  }
  if (lanes && counted != samples) state.SkipWithError("the lanes' samples are not the job's");
  state.counters["samples/s"] = benchmark::Counter(double(samples), benchmark::Counter::kIsRate);
  state.SetLabel(target);
}

// One ray through a block. z_planes: a view from above or below (planes along z, four gathers per vector);
// otherwise a tilted view with planes along x and z in the plane (z neighbours come in one 32-bit gather).
// straight: a view exactly along z (contiguous loads).
void segment(benchmark::State& state, const std::string& target, bool z_planes, bool straight) {
  const KernelsOf<MaxReducer>& k = kernels_named(target);
  Segment s{};
  s.block = bricks().data.data();
  s.su = z_planes ? kE * kE : kE;  // x or y
  s.sv = z_planes ? kE : 1;        // y or z
  s.sm = z_planes ? 1 : kE * kE;   // z or x planes
  s.d[0] = int64_t(0.41 * 4294967296.0);
  s.d[1] = int64_t(-0.27 * 4294967296.0);
  if (straight) s.d[0] = s.d[1] = 0;
  s.k0 = 0;
  s.count = kB - 1;
  int64_t samples = 0;
  for (auto _ : state) {
    for (int ray = 0; ray < 20; ++ray) {
      s.p0[0] = (int64_t(1) << 32) + int64_t(ray) * (int64_t(1) << 30);
      s.p0[1] = (int64_t(40) << 32) + int64_t(ray) * (int64_t(1) << 29);
      benchmark::DoNotOptimize(k.ray(s));
      samples += s.count;
    }
  }
  state.counters["samples/s"] = benchmark::Counter(double(samples), benchmark::Counter::kIsRate);
  state.SetLabel(target);
}

// A block job of a steep view (principal axis z) like one of a 512x512 frame of the 512x512x376 phantom at
// elevation 60, azimuth 20 (zoom 1): rows 1.8 voxels apart along y (0.4 along x), columns 1.7 voxels apart
// along x (-0.6 along y), positions moving (0.2, 0.55) voxels per plane; each row's columns in the block on
// each plane.
void steep(benchmark::State& state, const std::string& target) {
  const KernelsOf<MaxReducer>& k = kernels_named(target);
  auto fixed = [](double v) { return int64_t(v * 4294967296.0); };
  const int rows = 40, cols = 40, count = kB;
  const int64_t hi = (int64_t(kB) << 32) - 1, ec[2] = {fixed(1.7), fixed(-0.6)}, d[2] = {fixed(0.2), fixed(0.55)};
  std::vector<int64_t> base(2 * rows);
  std::vector<int32_t> ca(size_t(rows) * count, 0), cb(size_t(rows) * count, -1);
  std::vector<std::vector<uint16_t>> px(rows, std::vector<uint16_t>(cols, 0));
  std::vector<uint16_t*> pixels;
  int64_t per_job = 0;
  for (int i = 0; i < rows; ++i) {
    base[2 * i] = fixed(-6.0 + 0.4 * i);
    base[2 * i + 1] = fixed(8.0 + 1.8 * i - 10.0);
    pixels.push_back(px[size_t(i)].data());
    for (int k = 0; k < count; ++k)
      for (int c = 0; c < cols; ++c) {
        const int64_t u = base[2 * i] + c * ec[0] + k * d[0], v = base[2 * i + 1] + c * ec[1] + k * d[1];
        if (u < 0 || u > hi || v < 0 || v > hi) continue;
        int32_t& a = ca[size_t(i) * count + k];
        int32_t& b = cb[size_t(i) * count + k];
        if (a > b) a = c;
        b = c;
        ++per_job;
      }
  }
  SteepJob job{};
  job.block = bricks().data.data();
  job.edge = kE;
  job.k0 = 0;
  job.count = count;
  job.rows = rows;
  job.cols = cols;
  job.ec[0] = ec[0], job.ec[1] = ec[1], job.d[0] = d[0], job.d[1] = d[1];
  job.base = base.data();
  job.ca = ca.data();
  job.cb = cb.data();
  job.pixels = pixels.data();
  int64_t samples = 0;
  for (auto _ : state) {
    k.steep(job);
    benchmark::DoNotOptimize(px[0].data());
    samples += per_job;
  }
  state.counters["samples/s"] = benchmark::Counter(double(samples), benchmark::Counter::kIsRate);
  state.SetLabel(target);
}

// Trilinear column jobs as a rotation about z at 30 degrees and elevation 30 makes them at oversample 1: 56 samples
// 0.87 voxel apart in x and 0.5 in y, 30 rows 1.15 z voxels apart, z moving 0.5 voxels per sample.
void tri_column(benchmark::State& state, const std::string& target) {
  const KernelsOf<MaxReducer>& k = kernels_named(target);
  const int rows = 30, count = 50;
  std::vector<uint16_t> px(rows, 0);
  std::vector<int32_t> ra(count, 0), rb(count, rows - 1);
  TriColumnJob job{};
  job.block = bricks().data.data();
  job.sx = kE * kE;
  job.sy = kE;
  job.dx = int64_t(0.87 * 0.5 * 4294967296.0);
  job.dy = int64_t(0.5 * 0.5 * 4294967296.0);
  job.dv_row = int64_t(1.15 * 4294967296.0);
  job.dv_plane = -int64_t(0.5 * 0.5 * 4294967296.0);
  job.count = count;
  job.rows = rows;
  job.group = rows_per_tilt_group(simd_target_named(target == "scalar" ? "" : target), job.dv_row);
  job.ra = ra.data();
  job.rb = rb.data();
  job.pixels = px.data();
  int64_t samples = 0;
  for (auto _ : state) {
    for (int col = 0; col < 20; ++col) {
      job.px = int64_t(0.37 * col * 4294967296.0) % (int64_t(18) << 32);
      job.py = int64_t(0.23 * col * 4294967296.0) % (int64_t(18) << 32);
      job.pv = int64_t(13.3 * 4294967296.0);
      std::fill(px.begin(), px.end(), 0);
      k.tri_column(job);
      benchmark::DoNotOptimize(px.data());
      samples += int64_t(job.rows) * job.count;
    }
  }
  state.counters["samples/s"] = benchmark::Counter(double(samples), benchmark::Counter::kIsRate);
  state.SetLabel(target);
}

// One trilinear ray through a block (a steep view's samples: four 32-bit gathers per vector).
void tri_segment(benchmark::State& state, const std::string& target) {
  const KernelsOf<MaxReducer>& k = kernels_named(target);
  TriSegment s{};
  s.block = bricks().data.data();
  s.sx = kE * kE;
  s.sy = kE;
  s.d[0] = int64_t(0.31 * 4294967296.0);
  s.d[1] = int64_t(-0.22 * 4294967296.0);
  s.d[2] = int64_t(0.6 * 4294967296.0);
  s.count = 70;
  int64_t samples = 0;
  for (auto _ : state) {
    for (int ray = 0; ray < 20; ++ray) {
      s.p0[0] = (int64_t(1) << 32) + int64_t(ray) * (int64_t(1) << 30);
      s.p0[1] = (int64_t(40) << 32) + int64_t(ray) * (int64_t(1) << 29);
      s.p0[2] = (int64_t(2) << 32) + int64_t(ray) * (int64_t(1) << 28);
      benchmark::DoNotOptimize(k.tri(s));
      samples += s.count;
    }
  }
  state.counters["samples/s"] = benchmark::Counter(double(samples), benchmark::Counter::kIsRate);
  state.SetLabel(target);
}

// Bricks the 512x512x376 phantom, on `threads` cores (0: all): from a volume kept (a copy of its voxels into
// blocks, the blocks' pages requested first), or consumed (its pages given back as the bands are done), or into
// storage already written once (the copy alone, without the system's cost of fresh pages).
void brick(benchmark::State& state, int threads, bool consume, bool warm) {
  static const Volume v = make_phantom({512, 512, 376}, {0.7, 0.7, 1.0});
  std::unique_ptr<tbb::global_control> limit;
  if (threads > 0)
    limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, size_t(threads));
  BrickedVolume storage;
  if (warm) {
    storage = BrickedVolume::whole(v.dims, v.spacing, ScalarType::I16, kDefaultBlock, 0);
    storage.fill(BrickSource{v.raw.data(), ScalarType::I16, true, v.dims, v.spacing, nullptr, {}});
  }
  for (auto _ : state) {
    if (warm) {
      storage.fill(BrickSource{v.raw.data(), ScalarType::I16, true, v.dims, v.spacing, nullptr, {}});
      benchmark::DoNotOptimize(storage.block_max.data());
    } else if (consume) {
      state.PauseTiming();
      Volume copy = v;
      state.ResumeTiming();
      BrickSource src;
      src.data = copy.raw.data();
      src.type = ScalarType::U16;
      src.dims = copy.dims;
      src.spacing = copy.spacing;
      src.consume = &copy;
      const BrickedVolume bv = BrickedVolume::build(src, kDefaultBlock, 0);
      benchmark::DoNotOptimize(bv.block_max.data());
    } else {
      const BrickedVolume bv = BrickedVolume::build(v, kDefaultBlock);
      benchmark::DoNotOptimize(bv.block_max.data());
    }
  }
  state.SetBytesProcessed(int64_t(state.iterations()) * int64_t(v.raw.size() * 2));
}

// Volume rendering's two ways to a cell sample's gradient (docs/vrt.md), for samples scattered over a block in cache:
// central differences of its 4 voxels' neighbours read from the block (what the engine does), or the voxels'
// gradients stored beside them (3 floats per voxel, 6 times the 16-bit volume) and interpolated. Samples per second.
void vrt_gradient(benchmark::State& state, bool stored) {
  const BrickedVolume& bv = bricks();
  const uint16_t* blk = bv.data.data();
  VrtTable t;
  t.dims = {kE, kE, kE};
  const int64_t s[3] = {kE * kE, kE, 1};
  std::vector<float> field;  // [voxel][axis], the central differences of the block's interior
  if (stored) {
    field.assign(size_t(kE) * kE * kE * 3, 0.0f);
    for (int64_t x = 1; x < kB; ++x)
      for (int64_t y = 1; y < kB; ++y)
        for (int64_t z = 1; z < kB; ++z) {
          const int64_t at = x * s[0] + y * s[1] + z * s[2];
          for (int a = 0; a < 3; ++a)
            field[size_t(at) * 3 + size_t(a)] = float(int32_t(blk[at + s[a]]) - int32_t(blk[at - s[a]])) * t.inv2s[a];
        }
  }
  std::vector<int64_t> at(4096);
  std::vector<float> wu(at.size()), wv(at.size());
  uint32_t r = 12345;
  auto next = [&r] { return r = r * 1664525u + 1013904223u; };
  for (size_t i = 0; i < at.size(); ++i) {
    at[i] =
        int64_t(1 + next() % (kB - 3)) * s[0] + int64_t(1 + next() % (kB - 3)) * s[1] + int64_t(1 + next() % (kB - 3));
    wu[i] = float(next() % 1000) / 1000.0f;
    wv[i] = float(next() % 1000) / 1000.0f;
  }
  float sum = 0;
  for (auto _ : state) {
    for (size_t i = 0; i < at.size(); ++i) {
      float g[3];
      if (stored) {
        const float* c[4] = {&field[size_t(at[i]) * 3], &field[size_t(at[i] + s[1]) * 3],
                             &field[size_t(at[i] + s[2]) * 3], &field[size_t(at[i] + s[1] + s[2]) * 3]};
        for (int a = 0; a < 3; ++a) g[a] = lerp(lerp(c[0][a], c[1][a], wu[i]), lerp(c[2][a], c[3][a], wu[i]), wv[i]);
      } else {
        interior_cell_gradient(blk + at[i], s[1], s[2], s[0], t, 0, 1, 2, wu[i], wv[i], g);
      }
      sum += g[0] + g[1] + g[2];
    }
    benchmark::DoNotOptimize(sum);
  }
  state.SetItemsProcessed(int64_t(state.iterations()) * int64_t(at.size()));
}

}  // namespace

int main(int argc, char** argv) {
  for (int threads : {1, 0}) {
    const std::string t = threads ? "/1-thread" : "/all-threads";
    benchmark::RegisterBenchmark(("brick/kept" + t).c_str(), brick, threads, false, false)
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(("brick/consumed" + t).c_str(), brick, threads, true, false)
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(("brick/written-storage" + t).c_str(), brick, threads, false, true)
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
  }
  benchmark::RegisterBenchmark("vrt-gradient/from-bricks", vrt_gradient, false);
  benchmark::RegisterBenchmark("vrt-gradient/stored", vrt_gradient, true);
  std::vector<std::string> targets = simd_targets();
  targets.push_back("scalar");
  for (const auto& t : targets) {
    benchmark::RegisterBenchmark(("column/" + t).c_str(), column, t);
    benchmark::RegisterBenchmark(("column-tilted/" + t).c_str(), tilted, t, false);
    benchmark::RegisterBenchmark(("column-tilted-lanes/" + t).c_str(), tilted, t, true);
    benchmark::RegisterBenchmark(("gather-tilted/" + t).c_str(), segment, t, false, false);
    benchmark::RegisterBenchmark(("gather-top/" + t).c_str(), segment, t, true, false);
    benchmark::RegisterBenchmark(("straight-top/" + t).c_str(), segment, t, true, true);
    benchmark::RegisterBenchmark(("steep/" + t).c_str(), steep, t);
    benchmark::RegisterBenchmark(("trilinear-column/" + t).c_str(), tri_column, t);
    benchmark::RegisterBenchmark(("trilinear-gather/" + t).c_str(), tri_segment, t);
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
