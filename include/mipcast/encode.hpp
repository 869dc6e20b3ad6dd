#pragma once
// Encoding images to memory (PNG, NumPy .npy, NRRD) and writing them atomically: a temporary file in the
// target directory, renamed over the output on success, so that no partial output is ever left.
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/image.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// 8-bit gray PNG of width * height values, row 0 at the top: Paeth filter, zlib's run-length strategy at
/// `level` (a few ms for 512x512).
std::string encode_png(int width, int height, std::span<const uint8_t> gray, int level = 6);
/// 8-bit RGB PNG of width * height pixels (3 values each), row 0 at the top.
std::string encode_png_rgb(int width, int height, std::span<const uint8_t> rgb, int level = 6);
/// float32 values as a NumPy .npy file of shape (height, width, channels), or (height, width) for 1 channel.
std::string encode_npy_f32(int height, int width, int channels, std::span<const float> values);
/// The image's values (int16 for signed volumes, else uint16) as a NumPy .npy file, shape (height, width).
std::string encode_npy(const Image& img);
/// The same as a raw little-endian NRRD.
std::string encode_nrrd(const Image& img);

void write_png(const std::string& path, int width, int height, std::span<const uint8_t> gray, int level = 6);
void write_png_rgb(const std::string& path, int width, int height, std::span<const uint8_t> rgb, int level = 6);
void write_npy(const std::string& path, const Image& img);
void write_nrrd(const std::string& path, const Image& img);
/// The volume in the canonical frame as a raw little-endian NRRD (for other tools).
void write_nrrd_volume(const std::string& path, const Volume& v);
/// Writes `path` through a temporary file in the same directory, renamed on success; throws Error naming it.
void write_file_atomic(const std::string& path, const std::string& bytes);
/// For programs: makes SIGINT, SIGTERM, SIGHUP and SIGQUIT remove the temporary files being written before the
/// process ends, and turns a file size limit into a write error. Changes process-wide signal handlers, so a
/// library never calls it; a program's main may.
void install_output_cleanup();

MIPCAST_API_END
}  // namespace mipcast
