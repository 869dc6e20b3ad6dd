#pragma once
// Internal: scratch files the signal handlers of install_output_cleanup() remove (AtomicFile is public:
// mipcast/atomic_file.hpp).
#include <string>
#include <vector>

#include "mipcast/atomic_file.hpp"
#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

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

MIPCAST_INTERNAL_END
}  // namespace mipcast
