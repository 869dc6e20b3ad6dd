#pragma once
// Internal: the interface between MovieWriter (src/io/movie.cpp) and the movie module (src/io/movie_codecs.cpp).
#include <memory>
#include <string>
#include <vector>

#include "mipcast/atomic_file.hpp"
#include "mipcast/error.hpp"
#include "mipcast/export.hpp"
#include "mipcast/movie.hpp"
#include "module.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

struct MovieWriter::Impl {
  Impl(const std::string& path, int width, int height, int fps)
      : path(path), width(width), height(height), fps(fps), file(path) {}
  virtual ~Impl() = default;
  virtual void add(const std::vector<uint8_t>& gray) = 0;
  /// A colour frame: width * height red, green, blue triples.
  virtual void add_rgb(const std::vector<uint8_t>& rgb) = 0;
  virtual void finish() = 0;
  std::string encoder;
  std::string path;
  int width, height, fps;
  int coded_width = 0, coded_height = 0;
  int64_t frames = 0;
  AtomicFile file;
  std::string write_error;  // set by the C libraries' write callbacks, which must not throw
  bool finished = false;

  /// For the write callbacks: false (and the error kept) when the write failed.
  bool write(const void* data, size_t n) {
    try {
      file.write(data, n);
      return true;
    } catch (const Error& e) {
      if (write_error.empty()) write_error = e.what();
      return false;
    }
  }
  [[noreturn]] void fail(const std::string& what) {
    throw Error(write_error.empty() ? path + ": " + what : write_error);
  }
};

/// The movie module's entry (module_entry("movie", ...)).
struct MovieModule {
  ModuleHeader header;
  /// A writer of `format` for `path`; throws Error naming the file.
  std::unique_ptr<MovieWriter::Impl> (*open)(const std::string& path, int width, int height, int fps,
                                             MovieFormat format);
};

MIPCAST_INTERNAL_END
}  // namespace mipcast
