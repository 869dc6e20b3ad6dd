#pragma once
// Reading volumes (DICOM series, NIfTI, NRRD, MetaImage, raw, built-in phantom) into the canonical LPS frame.
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "mipcast/convert.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {

struct LoadOptions {
  std::optional<std::array<int64_t, 3>> raw_dims;  // raw files: X,Y,Z
  std::string raw_type;                            // raw files: u16be, i16le, f32le, ...
  std::optional<std::array<double, 3>> spacing;    // mm: required for raw, overrides the file's otherwise
  std::string series_uid;                          // a DICOM directory's series (default: the one with most slices)
  /// Parse DICOM, NIfTI, NRRD and MetaImage files in a child process, so that a parser abort or memory fault on a
  /// hostile file becomes an Error (the fuzzers switch it off to see the parsers' coverage).
  bool isolate = true;
  size_t memory_limit = 0;  // most bytes of the loaded volume; 0: the machine's available memory
};

struct Loaded {
  Volume volume;
  LoadInfo info;
};

/// Reads `inputs` (one path or phantom name, or several per-slice raw files) into the canonical frame.
/// Throws Error with a one-line message naming the file and the problem.
Loaded load_volume(const std::vector<std::string>& inputs, const LoadOptions& opt);

}  // namespace mipcast
