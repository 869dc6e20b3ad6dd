#pragma once
// A temporary file in an output's directory, renamed over the output on success and removed otherwise, also by the
// signal handlers of install_output_cleanup() (encode.hpp): no reader ever sees half an output. And scratch files,
// which those handlers remove too.
#include <cstddef>
#include <string>
#include <vector>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// An output written in place of `path` only when complete.
class AtomicFile {
 public:
  /// Creates `.NAME.tmp.XXXXXX` beside `path` (mode 0600 until commit). Throws Error naming `path`.
  explicit AtomicFile(const std::string& path);
  /// Removes the temporary file unless commit() succeeded.
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  int fd() const { return fd_; }
  const std::string& path() const { return path_; }
  /// The temporary file's path (until commit).
  std::string temporary_path() const { return tmp_.data(); }
  /// Writes all of `n` bytes at the current offset; throws Error("PATH: write failed: ...").
  void write(const void* data, size_t n);
  /// Makes the file 0644, syncs, closes and renames it over the output; throws Error naming the output.
  void commit();

 private:
  std::string path_;
  std::vector<char> tmp_;  // NUL-terminated; its address is registered with the signal handlers
  int fd_ = -1;
  int slot_ = -1;
  bool committed_ = false;
};

/// A scratch file the process makes and removes itself (e.g. a decompressed copy of an input): registered with the
/// signal handlers of install_output_cleanup() before it exists, removed by the destructor.
class ScratchFile {
 public:
  explicit ScratchFile(const std::string& path);
  ~ScratchFile();
  ScratchFile(const ScratchFile&) = delete;
  ScratchFile& operator=(const ScratchFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::vector<char> name_;  // NUL-terminated; its address is registered with the signal handlers
  int slot_ = -1;
};

MIPCAST_API_END
}  // namespace mipcast
