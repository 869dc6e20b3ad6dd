#pragma once
// Movies of 8-bit gray or RGB frames: MP4 (H.264), WebM (VP9), looping GIF and looping animated WebP, written
// atomically like the other outputs (a temporary file in the target directory, renamed by finish()).
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

enum class MovieFormat { Mp4, WebM, Gif, WebP };

/// The movie format of a file name by its extension (case-insensitive: .mp4, .webm, .gif, .webp), or none.
bool movie_format(const std::string& path, MovieFormat& format);
const char* movie_format_name(MovieFormat format);
/// Throws Error naming "fps" unless 1 <= fps <= 120 (frames per second).
void check_fps(int fps);

class MovieWriter {
 public:
  MovieWriter();
  /// Without a successful finish(), the temporary file is removed: no partial movie is left.
  ~MovieWriter();
  MovieWriter(const MovieWriter&) = delete;
  MovieWriter& operator=(const MovieWriter&) = delete;

  /// Starts `path` (format from its extension) for frames of width x height at `fps` frames per second.
  /// MP4 frames of odd width or height are padded to even ones by repeating the last column or row
  /// (H.264 4:2:0 needs even sizes). Throws Error naming the file.
  void open(const std::string& path, int width, int height, int fps);
  /// One frame: width * height gray values, row 0 at the top.
  void add_frame(const std::vector<uint8_t>& gray);
  /// One colour frame: width * height red, green, blue triples, row 0 at the top (GIF: a palette of 256 colours
  /// per frame, quantised by giflib).
  void add_frame_rgb(const std::vector<uint8_t>& rgb);
  /// Flushes the encoder, writes the trailer and renames the file into place.
  void finish();
  /// The encoder in use, e.g. "libx264 (H.264)", once open.
  std::string encoder() const;
  /// Size of the encoded frames (for MP4 the padded size).
  int coded_width() const;
  int coded_height() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

MIPCAST_API_END
}  // namespace mipcast
