#pragma once
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <string>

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

}  // namespace mipcast::test
