#pragma once
// Reading volumes (DICOM series, NIfTI, NRRD, MetaImage, raw, built-in phantom) into the canonical LPS
// frame, and writing images (PNG, NumPy .npy, NRRD) atomically.
#include <array>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "mipcast/image.hpp"
#include "mipcast/volume.hpp"
#include "mipcast/window.hpp"  // window_image, default_window

namespace mipcast {

struct LoadOptions {
  std::optional<std::array<int64_t, 3>> raw_dims;  // --raw-dims X,Y,Z
  std::string raw_type;                            // --raw-type u16be, i16le, f32le, ...
  std::optional<std::array<double, 3>> spacing;    // --spacing: required for raw, overrides others
  std::string series_uid;                          // --series UID for a DICOM directory
};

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
};

struct Loaded {
  Volume volume;
  LoadInfo info;
};

/// Reads `inputs` (one path or phantom name, or several per-slice raw files) into the canonical frame.
/// Throws Error with a one-line message naming the file and the problem.
Loaded load_volume(const std::vector<std::string>& inputs, const LoadOptions& opt);

/// Files in the formats read through ITK (DICOM, NIfTI, NRRD, MetaImage) are parsed in a child process (on
/// by default), so that a parser abort or memory fault on a hostile file becomes an Error. The fuzzers
/// switch it off to see the parsers' coverage.
void set_reader_isolation(bool on);

// ---- conversion shared by the readers ----
/// Slice z (file axis 2) of a volume in file index order: a pointer to it, either into storage of its own
/// or into `scratch` (room for one slice), where it may read it.
template <class T>
using SliceSource = std::function<const T*(int64_t z, T* scratch)>;
/// Builds a canonical 16-bit volume (see README, Volumes) from slices read one at a time, so that the file's
/// own type never needs a whole volume of memory. Integer data that fits 16 bits is read once; other data
/// (floats, wider ranges) is read twice, first for its range.
template <class T>
void slices_to_volume(const SliceSource<T>& slice, const std::array<int64_t, 3>& dims,
                      const std::array<double, 3>& spacing, LoadInfo& info, Volume& out);
/// The same for a whole native buffer in file index order.
template <class T>
void convert_to_volume(const T* src, const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                       LoadInfo& info, Volume& out);
/// Fills axis_to_canonical, flipped and obliquity_deg from info.direction.
void snap_orientation(LoadInfo& info);

// ---- output ----
/// 8-bit gray PNG; `level` is zlib's compression level (6: libpng's default; 3 writes MIP frames about twice as
/// fast, 15-20% larger).
void write_png(const std::string& path, int width, int height, const std::vector<uint8_t>& gray, int level = 6);
void write_npy(const std::string& path, const Image& img);
void write_nrrd(const std::string& path, const Image& img);
/// The volume in the canonical frame as a raw little-endian NRRD (for other tools).
void write_nrrd_volume(const std::string& path, const Volume& v);
/// Makes SIGINT, SIGTERM, SIGHUP and SIGQUIT remove the temporary files being written before the process
/// ends, and turns a file size limit into a write error (call once, from main).
void install_output_cleanup();
/// Writes `path` through a temporary file in the same directory, renamed on success.
void write_file_atomic(const std::string& path, const std::string& bytes);

}  // namespace mipcast
