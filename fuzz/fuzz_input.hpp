#pragma once
// Fuzz inputs: how one byte string becomes the files (and options) of one input path of mipcast. Shared by the
// libFuzzer targets (fuzz/fuzz_target.cpp), the seed writer and the crash-regression test.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "mipcast/io.hpp"

namespace mipcast::fuzz {

enum class Kind { Dicom, DicomSeries, DicomNative, Nifti, Nrrd, MetaImage, Raw, Brick, Cli, Request, Tf };

const char* kind_name(Kind k);
std::vector<Kind> all_kinds();
Kind parse_kind(const std::string& name);  // throws Error

/// Separates the files of a multi-file input (detached headers, DICOM series).
inline constexpr char kPartMarker[] = "\n--mipcast-part--\n";

/// Joins parts with kPartMarker (for seeds).
std::string join_parts(const std::vector<std::string>& parts);
/// Joins command-line arguments with NUL bytes (for seeds).
std::string join_args(const std::vector<std::string>& args);

/// Layout of the bytes per kind:
///   Dicom: one file, in.dcm.   DicomSeries: parts, one .dcm file each (at most 16), in one directory.
///   DicomNative: as DicomSeries, but read only by the code that runs in the rendering process itself: the element
///        walk of every file (check_dicom_dir) and mipcast's native reader (read_native_dicom_dir); no GDCM, no
///        reader child, so that any crash or sanitizer report is a fault of the rendering process.
///   Nifti: byte 0 bit 0 picks in.nii or in.nii.gz; the rest is the file.
///   Nrrd: byte 0 bit 0 picks attached (in.nrrd = rest) or detached (parts: in.nhdr, in.raw, in.raw.gz).
///   MetaImage: byte 0 bit 0 picks in.mha (rest) or detached (parts: in.mhd, in.raw, in.zraw).
///   Raw: bytes 0-5 dims as 3 little-endian uint16, byte 6 the type (index into raw_type_names), byte 7 flags
///        (bit 0: the data parts are slice files in a directory; bit 1: no --spacing); the rest is the data.
///   Brick: one file, in.mipc.
struct Case {
  std::vector<std::string> inputs;
  LoadOptions options;
};
/// What every case's load options start from (the fuzz targets set them once).
struct Settings {
  size_t memory_limit = 0;  // LoadOptions::memory_limit and the engines' limit
  bool isolate = true;      // LoadOptions::isolate
};
Settings& settings();

/// Writes the files of `data` into `dir` (created, emptied first).
Case unpack(Kind k, const uint8_t* data, size_t size, const std::filesystem::path& dir);
const std::vector<std::string>& raw_type_names();

/// Loads the case (DicomNative: walks and reads it natively; a series the native reader leaves to GDCM ends there);
/// on success renders a small view with the reference and every engine level and traps
/// unless all images are equal. mipcast::Error is the expected outcome for bad input and is swallowed;
/// anything else (another exception, a crash, a sanitizer report) is a finding.
void run_load(Kind k, const uint8_t* data, size_t size, const std::filesystem::path& dir);
/// "mipcast" followed by the NUL-separated arguments of `data`.
std::vector<std::string> split_args(const uint8_t* data, size_t size);
/// Parses NUL-separated arguments with the mipcast command line and checks the option values (no IO).
void run_cli(const uint8_t* data, size_t size);
/// Answers the bytes as the target of a GET to mipcast serve (e.g. "/api/render?size=8x8&mode=aip"); traps on a
/// status other than 200, 400, 404, 409 and 503, or an error reply that is not one line.
void run_request(const uint8_t* data, size_t size);
/// Parses the bytes as a transfer function file (JSON, --tf); one that parses volume renders a small phantom with the
/// engine and the reference and traps unless they agree bit for bit. mipcast::Error is the expected outcome for a bad
/// file.
void run_tf(const uint8_t* data, size_t size);

}  // namespace mipcast::fuzz
