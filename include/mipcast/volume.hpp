#pragma once
// A 3-D scalar volume in mipcast's canonical frame: index axes i, j, k increase toward the patient's
// Left, Posterior and Superior (DICOM LPS). Voxels are 16-bit; signed volumes are stored with a bias
// of 32768 so that every engine works on one unsigned, order-preserving representation.
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

enum class ValueType { U16, I16 };

/// How a 16-bit value maps to the physical quantity the file defines: physical = value * slope + intercept.
/// `exact` is true when the stored values are the file's values (after its own rescale) without mapping.
struct ValueMap {
  double slope = 1.0;
  double intercept = 0.0;
  bool exact = true;
  double physical(int32_t value) const { return value * slope + intercept; }
};

struct Volume {
  std::array<int64_t, 3> dims{0, 0, 0};          // nx, ny, nz (each >= 2)
  std::array<double, 3> spacing{1.0, 1.0, 1.0};  // mm
  ValueType type = ValueType::U16;
  ValueMap map;
  std::vector<uint16_t> raw;  // x fastest; raw = value + bias()
  uint16_t min_raw = 0;       // smallest and largest raw voxel (see update_range)
  uint16_t max_raw = 0;

  int32_t bias() const { return type == ValueType::I16 ? 32768 : 0; }
  int32_t value(uint16_t r) const { return int32_t(r) - bias(); }
  uint16_t to_raw(int32_t v) const { return uint16_t(v + bias()); }
  size_t voxel_count() const { return size_t(dims[0]) * size_t(dims[1]) * size_t(dims[2]); }
  size_t index(int64_t i, int64_t j, int64_t k) const { return size_t((k * dims[1] + j) * dims[0] + i); }
  uint16_t at(int64_t i, int64_t j, int64_t k) const { return raw[index(i, j, k)]; }
  /// Allocates raw storage for dims (checked against overflow and `memory_limit`, 0: the available memory);
  /// errors name `name`.
  void allocate(const std::string& name, size_t memory_limit = 0);
  void update_range();
};

/// A volume's geometry and values, without its voxels (what a renderer keeps of it).
struct VolumeInfo {
  std::array<int64_t, 3> dims{0, 0, 0};
  std::array<double, 3> spacing{1, 1, 1};
  ValueType type = ValueType::U16;
  ValueMap map;
  uint16_t min_raw = 0, max_raw = 0;  // smallest and largest voxel (raw = value + bias)
  int32_t bias() const { return type == ValueType::I16 ? 32768 : 0; }
  double min_physical() const { return map.physical(int32_t(min_raw) - bias()); }
  double max_physical() const { return map.physical(int32_t(max_raw) - bias()); }
};

VolumeInfo volume_info(const Volume& v);

/// The storage rule of every input (files, callers' arrays and buffers): 16-bit integer values whose smallest is
/// `min_value` are stored unsigned (raw = value) when none is negative, else signed (raw = value + 32768). The
/// rule decides the raw values the samples interpolate, so one volume renders the same bits however it arrives.
inline ValueType storage_type(int32_t min_value) { return min_value >= 0 ? ValueType::U16 : ValueType::I16; }

/// Stores an int16 volume whose values are all >= 0 as uint16 (the type a whole load gives such values, where a
/// part of it loads as int16); throws Error naming the volume when a value is negative.
void make_unsigned(Volume& v);

/// The element type of a caller's voxel buffer.
enum class ScalarType { U8, I16, U16 };
const char* scalar_type_name(ScalarType t);  // "uint8", "int16", "uint16"
size_t scalar_size(ScalarType t);            // bytes

/// Voxels in a caller's memory, x fastest, then y, then z (a C array [nz][ny][nx]), in the canonical frame
/// (index axes toward Left, Posterior, Superior). The renderer reads them once while bricking and keeps no
/// pointer to them.
struct VolumeBuffer {
  const void* data = nullptr;
  ScalarType type = ScalarType::U16;
  std::array<int64_t, 3> dims{0, 0, 0};          // nx, ny, nz
  std::array<double, 3> spacing{1.0, 1.0, 1.0};  // mm
  size_t bytes = 0;                              // the buffer's size, checked against dims
  ValueMap map;                                  // physical = value * slope + intercept (e.g. a scanner's rescale)
};

/// Throws Error naming the buffer's problem: no data, dims, spacing, or fewer bytes than dims and type need.
void check_buffer(const VolumeBuffer& buf);
/// A copy of a buffer as a Volume (for the reference renderer, or to keep the voxels); memory_limit 0: available.
Volume to_volume(const VolumeBuffer& buf, size_t memory_limit = 0);

/// Where a part of a volume sits in the whole: the part's voxels are the whole's voxels origin .. origin + dims - 1.
struct PartPlace {
  std::array<int64_t, 3> whole_dims{0, 0, 0};  // canonical dims of the whole volume
  std::array<int64_t, 3> origin{0, 0, 0};      // canonical index of the part's first voxel
};

/// Checks dims (each >= 2, product and bytes without overflow, bytes_per_voxel * voxels <= memory_limit, where 0 is
/// the available memory); throws Error (MemoryError past the limit) naming `name`.
void check_dims(const std::string& name, const std::array<int64_t, 3>& dims, size_t bytes_per_voxel,
                size_t memory_limit = 0);
/// The machine's available memory in bytes (MemAvailable).
size_t available_memory();

/// Built-in synthetic CT angiography phantom: air, a soft-tissue body with noise, a bone-like shell and a
/// branching tree of contrasted vessels of several radii; values in Hounsfield units (int16). Deterministic.
Volume make_phantom(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing = {1, 1, 1},
                    size_t memory_limit = 0);
/// Planes planes[0] .. planes[1] (inclusive, along z) of make_phantom(dims, spacing), without the others.
Volume make_phantom(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                    const std::array<int64_t, 2>& planes, size_t memory_limit = 0);

/// Parses "phantom:N" or "phantom:NXxNYxNZ"; returns false if `spec` is not a phantom name.
bool parse_phantom_spec(const std::string& spec, std::array<int64_t, 3>& dims);

const char* type_name(ValueType t);

MIPCAST_API_END
}  // namespace mipcast
