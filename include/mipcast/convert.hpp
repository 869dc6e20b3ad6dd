#pragma once
// Conversion of voxels of any type in a file's index order into the canonical 16-bit volume (README, Volumes),
// shared by the readers and by callers with data of their own.
#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// What a reader found in a file, and how it was mapped into the canonical frame.
struct LoadInfo {
  std::string format;       // "DICOM", "NIfTI", "NRRD", "MetaImage", "raw", "phantom"
  std::string stored_type;  // component type in the file (after the file's own rescale)
  std::array<int64_t, 3> dims_as_read{0, 0, 0};
  std::array<double, 3> spacing_as_read{0, 0, 0};
  std::array<std::array<double, 3>, 3> direction{};  // columns: file index axes in LPS
  std::array<int, 3> axis_to_canonical{0, 1, 2};     // file axis a becomes canonical axis axis_to_canonical[a]
  std::array<bool, 3> flipped{false, false, false};  // file axis a runs toward R, A or I and was flipped
  double obliquity_deg = 0.0;                        // residual angle after snapping to the nearest axes
  bool has_orientation = true;
  std::string series_uid;
  int series_count = 0;
  int slice_count = 0;
  std::vector<std::string> warnings;
  std::string description;  // a brick file's saved description (docs/brickfile.md)
};

/// Slice z (file axis 2) of a volume in file index order: a pointer to it, either into storage of its own
/// or into `scratch` (room for one slice), where it may read it.
template <class T>
using SliceSource = std::function<const T*(int64_t z, T* scratch)>;
/// Builds a canonical 16-bit volume (see README, Volumes) from slices read one at a time, so that the file's
/// own type never needs a whole volume of memory. Integer data that fits 16 bits is read once; other data
/// (floats, wider ranges) is read twice, first for its range.
template <class T>
void slices_to_volume(const SliceSource<T>& slice, const std::array<int64_t, 3>& dims,
                      const std::array<double, 3>& spacing, LoadInfo& info, Volume& out, size_t memory_limit = 0);
/// How slices_to_volume reads a volume's slices.
struct SliceOptions {
  size_t memory_limit = 0;  // most bytes of the volume; 0: the machine's available memory
  /// The slices are some of a whole volume's (LoadOptions::part). A part accepts only the values that the whole's
  /// conversion stores the same whatever its range: integers that fit 16 bits, as int16 when T is signed and uint16
  /// otherwise; anything else throws Error("volume: loading a part needs ...").
  bool part = false;
  /// Slices read and placed on this many threads at once (std::thread, so a forked reader child may use it): `slice`
  /// is then called concurrently, each call with a scratch of its own. The result is the same for any number.
  int threads = 1;
  /// When not empty: told the fraction of the slices read in the first pass, one call at a time.
  std::function<void(double)> progress;
};
template <class T>
void slices_to_volume(const SliceSource<T>& slice, const std::array<int64_t, 3>& dims,
                      const std::array<double, 3>& spacing, LoadInfo& info, Volume& out, const SliceOptions& opt);
/// The same for a whole native buffer in file index order.
template <class T>
void convert_to_volume(const T* src, const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                       LoadInfo& info, Volume& out, size_t memory_limit = 0);
/// Fills axis_to_canonical, flipped and obliquity_deg from info.direction.
void snap_orientation(LoadInfo& info);

MIPCAST_API_END
}  // namespace mipcast
