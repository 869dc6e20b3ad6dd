#pragma once
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "mipcast/geometry.hpp"
#include "mipcast/image.hpp"
#include "mipcast/volume.hpp"

namespace mipcast::test {

/// A fresh, empty directory for one test.
inline std::filesystem::path temp_dir(const std::string& name) {
  auto p = std::filesystem::temp_directory_path() / ("mipcast_test_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p;
}

/// The shared real datasets, or "" when absent (tests then skip).
inline std::string datasets_dir() {
  if (const char* env = std::getenv("MIPCAST_DATASETS")) return env;
  std::error_code ec;
  return std::filesystem::is_directory(MIPCAST_DATASETS, ec) ? MIPCAST_DATASETS : "";
}

/// A small volume with a distinct value at every voxel (a hash), for exact indexing checks.
inline Volume hashed_volume(std::array<int64_t, 3> dims, std::array<double, 3> spacing, ValueType type) {
  Volume v;
  v.dims = dims;
  v.spacing = spacing;
  v.type = type;
  v.allocate("test");
  for (size_t i = 0; i < v.raw.size(); ++i) v.raw[i] = uint16_t((i * 2654435761u) >> 7);
  v.update_range();
  return v;
}

/// Expects two images to be equal bit for bit, saying where they differ first.
inline void expect_same(const Image& a, const Image& b, const std::string& what) {
  ASSERT_EQ(a.width, b.width);
  ASSERT_EQ(a.height, b.height);
  size_t diff = 0, first = 0;
  for (size_t i = 0; i < a.raw.size(); ++i)
    if (a.raw[i] != b.raw[i] && diff++ == 0) first = i;
  ASSERT_EQ(diff, 0u) << what << ": " << diff << " pixels differ, first at (" << first % a.width << ", "
                      << first / a.width << "): " << a.raw[first] << " vs " << b.raw[first];
}

/// A random camera for the i-th random view: azimuth, elevation, zoom and size, with some views exactly
/// axis-aligned, some at elevation +-90 and some at elevation 0 (a frame of a rotation about z: the column path).
inline ViewParams random_camera(std::mt19937& rng, int i, int max_size) {
  std::uniform_real_distribution<double> az(-360, 360), el(-90, 90), zoom(0.5, 3.0);
  std::uniform_int_distribution<int> size(7, max_size), special(0, 5);
  ViewParams p;
  p.azimuth = az(rng);
  p.elevation = el(rng);
  switch (special(rng)) {
    case 0:
      p.azimuth = 90.0 * (i % 4);
      p.elevation = 0;
      break;
    case 1:
      p.elevation = (i % 2) ? 90 : -90;
      break;
    case 2:
      p.elevation = 0;
      break;
    default:
      break;
  }
  p.zoom = zoom(rng);
  p.width = size(rng);
  p.height = size(rng);
  return p;
}

// Random views (some axis-aligned, some rotations about z, some perspective) with the given mode and random slabs and
// crop boxes.
inline std::vector<ViewParams> random_views(const std::array<int64_t, 3>& dims, const std::array<double, 3>& sp,
                                            Mode mode, int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(0, 1);
  double diag = 0;
  for (int a = 0; a < 3; ++a) diag += std::pow((dims[a] - 1) * sp[a], 2);
  diag = std::sqrt(diag);
  std::vector<ViewParams> views;
  for (int i = 0; i < n; ++i) {
    ViewParams p = test::random_camera(rng, i, 70);
    p.mode = mode;
    if (unit(rng) < 0.3) {  // perspective: default distance, or an eye anywhere from inside the volume to far out
      p.perspective = 5 + 95 * unit(rng);
      if (unit(rng) < 0.5) p.distance = diag / 2 * (0.3 + 2.7 * unit(rng));
    }
    if (unit(rng) < 0.5) {
      p.slab = unit(rng) * diag * 0.6;
      p.slab_offset = (unit(rng) - 0.5) * diag * 0.6;
    }
    if (unit(rng) < 0.5) {
      p.crop = true;
      for (int a = 0; a < 3; ++a) {
        std::uniform_int_distribution<int64_t> idx(0, dims[a] - 1);
        int64_t x = idx(rng), y = idx(rng);
        p.crop_box.lo[a] = std::min(x, y);
        p.crop_box.hi[a] = std::max(x, y);
      }
    }
    views.push_back(p);
  }
  return views;
}

// Planes first..last along `axis` of v, as a volume of their own.
inline Volume crop_planes(const Volume& v, int axis, int64_t first, int64_t last) {
  Volume out;
  out.dims = v.dims;
  out.dims[axis] = last - first + 1;
  out.spacing = v.spacing;
  out.type = v.type;
  out.map = v.map;
  out.allocate("part");
  for (int64_t k = 0; k < out.dims[2]; ++k)
    for (int64_t j = 0; j < out.dims[1]; ++j)
      for (int64_t i = 0; i < out.dims[0]; ++i) {
        int64_t x[3] = {i, j, k};
        x[axis] += first;
        out.raw[out.index(i, j, k)] = v.at(x[0], x[1], x[2]);
      }
  out.update_range();
  return out;
}

inline std::string describe(const ViewParams& p) {
  std::ostringstream o;
  o << mode_name(p.mode) << " az " << p.azimuth << " el " << p.elevation << " zoom " << p.zoom << " size " << p.width
    << "x" << p.height << " slab " << p.slab << "@" << p.slab_offset;
  if (p.perspective > 0) o << " perspective " << p.perspective << " distance " << p.distance;
  if (p.sampling == Sampling::Trilinear) o << " trilinear x" << p.oversample;
  if (p.crop)
    o << " crop " << p.crop_box.lo[0] << ".." << p.crop_box.hi[0] << "," << p.crop_box.lo[1] << ".." << p.crop_box.hi[1]
      << "," << p.crop_box.lo[2] << ".." << p.crop_box.hi[2];
  return o.str();
}

}  // namespace mipcast::test
