// Conversion of native buffers into canonical 16-bit volumes, and orientation snapping.
#include "mipcast/convert.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>
#include <sstream>
#include <type_traits>

#include "mipcast/error.hpp"
#include "mipcast/threads.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN  // the templates and their instantiations that the headers declare

    void
    snap_orientation(LoadInfo& info) {
  const auto& d = info.direction;  // d[row][col]: component `row` (L, P, S) of file axis `col`
  std::array<int, 3> best{0, 1, 2};
  double best_score = -1;
  std::array<int, 3> perm{0, 1, 2};
  do {
    double score = 0;
    for (int a = 0; a < 3; ++a) score += std::abs(d[perm[a]][a]);
    if (score > best_score + 1e-12) {
      best_score = score;
      best = perm;
    }
  } while (std::next_permutation(perm.begin(), perm.end()));
  info.axis_to_canonical = best;
  info.obliquity_deg = 0;
  for (int a = 0; a < 3; ++a) {
    const double comp = d[best[a]][a];
    info.flipped[a] = comp < 0;
    const double norm = std::sqrt(d[0][a] * d[0][a] + d[1][a] * d[1][a] + d[2][a] * d[2][a]);
    const double c = norm > 0 ? std::min(1.0, std::abs(comp) / norm) : 1.0;
    info.obliquity_deg = std::max(info.obliquity_deg, std::acos(c) * 180.0 / M_PI);
  }
  if (info.obliquity_deg > 0.01) {
    std::ostringstream w;
    w.precision(3);
    w << "oblique orientation: snapped to the nearest axes, residual " << info.obliquity_deg << " deg (no resampling)";
    info.warnings.push_back(w.str());
  }
}

template <class T>
void slices_to_volume(const SliceSource<T>& slice, const std::array<int64_t, 3>& dims,
                      const std::array<double, 3>& spacing, LoadInfo& info, Volume& out, const SliceOptions& opt) {
  const size_t memory_limit = opt.memory_limit;
  const bool part = opt.part;
  const std::function<void(double)>& progress = opt.progress;
  int threads = opt.threads;
  const size_t per = size_t(dims[0]) * size_t(dims[1]), n = per * size_t(dims[2]);
  std::array<int64_t, 3> cdims;
  for (int a = 0; a < 3; ++a) {
    cdims[info.axis_to_canonical[a]] = dims[a];
    out.spacing[info.axis_to_canonical[a]] = spacing[a];
  }
  out.dims = cdims;
  out.allocate("volume", memory_limit);
  // Where file voxel (0, y, z) goes, and the step per file x: permutation and flips only.
  const int64_t cs[3] = {1, cdims[0], cdims[0] * cdims[1]};
  int64_t step[3], base = 0;
  for (int a = 0; a < 3; ++a) {
    const int64_t st = cs[info.axis_to_canonical[a]];
    if (info.flipped[a]) {
      base += (dims[a] - 1) * st;
      step[a] = -st;
    } else {
      step[a] = st;
    }
  }
  uint16_t* dst = out.raw.data();
  // Calls put(index in the volume, value) for every voxel of file slice z.
  auto place = [&](int64_t z, const T* src, auto&& put) {
    size_t i = 0;
    for (int64_t y = 0; y < dims[1]; ++y) {
      int64_t o = base + z * step[2] + y * step[1];
      for (int64_t x = 0; x < dims[0]; ++x, ++i, o += step[0]) put(o, src[i]);
    }
  };
  // Each worker reads its slices into a scratch of its own; every slice goes to voxels of its own.
  threads = std::max(1, std::min<int>(threads, int(dims[2])));
  std::vector<std::vector<T>> scratch(static_cast<size_t>(threads), std::vector<T>(per));
  const auto each_slice = [&](auto&& f) {
    if (threads == 1) {
      for (int64_t z = 0; z < dims[2]; ++z) f(z, 0);
    } else {
      for_each_index(size_t(dims[2]), threads, [&](size_t z, int w) { f(int64_t(z), w); });
    }
  };

  // Pass 1: range, and whether every value is an integer. Integers are stored at once as
  // (v + 32768) mod 65536, which is exact for either 16-bit type the range may call for: for int16 it is the
  // biased value, for uint16 (0 <= v <= 65535) the value with its top bit flipped.
  struct Seen {
    double lo = std::numeric_limits<double>::infinity(), hi = -std::numeric_limits<double>::infinity();
    bool integral = true;
    size_t nonfinite = 0;
  };
  std::vector<Seen> seen(static_cast<size_t>(threads));
  // Slices read, and the count last reported: reports rise, one at a time (a worker that finds another reporting
  // goes on), and the last is of all of them.
  std::atomic<int64_t> read{0};
  int64_t reported = 0;
  std::mutex reporting;
  const auto report = [&](bool last) {
    if (!progress) return;
    std::unique_lock lock(reporting, std::defer_lock);
    if (last)
      lock.lock();
    else if (!lock.try_lock())
      return;
    const int64_t done = read.load();
    if (done > reported) progress(double(reported = done) / double(dims[2]));
  };
  each_slice([&](int64_t z, int w) {
    Seen& s = seen[size_t(w)];
    place(z, slice(z, scratch[size_t(w)].data()), [&](int64_t o, T t) {
      const double v = double(t);
      if constexpr (std::is_floating_point_v<T>) {
        if (!std::isfinite(v)) {
          ++s.nonfinite;
          return;
        }
        if (s.integral && v != std::floor(v)) s.integral = false;
      }
      s.lo = std::min(s.lo, v);
      s.hi = std::max(s.hi, v);
      if (s.integral && v >= -32768 && v <= 65535) dst[o] = uint16_t(uint64_t(int64_t(v) + 32768));
    });
    ++read;
    report(false);
  });
  report(true);
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  bool integral = true;
  size_t nonfinite = 0;
  for (const Seen& s : seen) {
    lo = std::min(lo, s.lo);
    hi = std::max(hi, s.hi);
    integral = integral && s.integral;
    nonfinite += s.nonfinite;
  }
  if (nonfinite == n) throw Error("volume: no finite voxel value");
  if (nonfinite) info.warnings.push_back(std::to_string(nonfinite) + " non-finite voxels set to the minimum");

  ValueMap map;
  if (part) {  // the whole's type and exact values, whatever this part's range
    constexpr bool is_signed = std::is_signed_v<T>;
    if (!integral || nonfinite || lo < (is_signed ? -32768 : 0) || hi > (is_signed ? 32767 : 65535))
      throw Error("volume: loading a part needs integer data that fits 16 bits (this file stores " + info.stored_type +
                  "); convert it first");
    out.type = is_signed ? ValueType::I16 : ValueType::U16;
  } else if (integral && lo >= -32768 && hi <= (lo < 0 ? 32767 : 65535)) {
    out.type = storage_type(int32_t(lo));
  } else {
    out.type = ValueType::U16;
    map.exact = false;
    map.intercept = lo;
    map.slope = hi > lo ? (hi - lo) / 65535.0 : 1.0;
    std::ostringstream w;
    w << "values " << lo << ".." << hi << " do not fit 16 bits exactly: mapped linearly, step " << map.slope;
    info.warnings.push_back(w.str());
  }
  out.map = map;
  if (map.exact && integral) {
    // Non-finite voxels (never stored) take the minimum.
    const uint16_t low = uint16_t(uint64_t(int64_t(lo) + 32768));
    if (nonfinite)
      each_slice([&](int64_t z, int w) {
        place(z, slice(z, scratch[size_t(w)].data()), [&](int64_t o, T t) {
          if (!std::isfinite(double(t))) dst[o] = low;
        });
      });
    if (out.type == ValueType::U16)
      for (size_t i = 0; i < n; ++i) dst[i] ^= 0x8000;
  } else {
    // Pass 2, now that the range is known (the slices are read again).
    const int32_t bias = out.bias();
    each_slice([&](int64_t z, int w) {
      place(z, slice(z, scratch[size_t(w)].data()), [&](int64_t o, T t) {
        const double v = double(t);
        if (!map.exact) {
          const double r = std::isfinite(v) ? (v - lo) / map.slope : 0.0;
          dst[o] = uint16_t(std::clamp(std::lround(r), 0L, 65535L));
        } else {
          dst[o] = uint16_t(int32_t(std::isfinite(v) ? v : lo) + bias);
        }
      });
    });
  }
  out.update_range();
}

template <class T>
void slices_to_volume(const SliceSource<T>& slice, const std::array<int64_t, 3>& dims,
                      const std::array<double, 3>& spacing, LoadInfo& info, Volume& out, size_t memory_limit) {
  SliceOptions opt;
  opt.memory_limit = memory_limit;
  slices_to_volume(slice, dims, spacing, info, out, opt);
}

template <class T>
void convert_to_volume(const T* src, const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                       LoadInfo& info, Volume& out, size_t memory_limit) {
  const size_t per = size_t(dims[0]) * size_t(dims[1]);
  slices_to_volume<T>([&](int64_t z, T*) { return src + per * size_t(z); }, dims, spacing, info, out, memory_limit);
}

#define MIPCAST_CONVERT(T)                                                                                             \
  template void convert_to_volume<T>(const T*, const std::array<int64_t, 3>&, const std::array<double, 3>&, LoadInfo&, \
                                     Volume&, size_t);                                                                 \
  template void slices_to_volume<T>(const SliceSource<T>&, const std::array<int64_t, 3>&,                              \
                                    const std::array<double, 3>&, LoadInfo&, Volume&, size_t);                         \
  template void slices_to_volume<T>(const SliceSource<T>&, const std::array<int64_t, 3>&,                              \
                                    const std::array<double, 3>&, LoadInfo&, Volume&, const SliceOptions&);
MIPCAST_CONVERT(uint8_t)
MIPCAST_CONVERT(int8_t)
MIPCAST_CONVERT(uint16_t)
MIPCAST_CONVERT(int16_t)
MIPCAST_CONVERT(uint32_t)
MIPCAST_CONVERT(int32_t)
MIPCAST_CONVERT(uint64_t)
MIPCAST_CONVERT(int64_t)
MIPCAST_CONVERT(float)
MIPCAST_CONVERT(double)
#undef MIPCAST_CONVERT

MIPCAST_INTERNAL_END
}  // namespace mipcast
