#pragma once
// Read-only file mappings that survive their file changing underneath (docs/robustness.md, "Files that change
// while mapped"). A read of a page that the file no longer holds (it was truncated or shrunk) would raise SIGBUS
// and end the process; for a watched mapping, the library's SIGBUS handler instead puts zero pages over the whole
// mapping, marks it changed and lets the read go on. The code that read it then calls check(), which throws.
#include <sys/stat.h>

#include <atomic>
#include <cstddef>
#include <string>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

class MappingWatch {
 public:
  /// Watches the mapping [addr, addr + bytes) (addr page-aligned, as mmap gives it) of the open file `fd` (duplicated:
  /// the caller may close its own), named `name` in errors. `as_mapped`: the file's state when its contents were
  /// checked (its size and modification time are compared with the file's on each check). The first watch installs
  /// the SIGBUS handler.
  MappingWatch(const void* addr, size_t bytes, int fd, const struct stat& as_mapped, std::string name);
  /// Stops watching; call before unmapping.
  ~MappingWatch();
  MappingWatch(const MappingWatch&) = delete;
  MappingWatch& operator=(const MappingWatch&) = delete;

  /// True once a read hit a page that the file no longer held (the mapping reads zeros from then on).
  bool faulted() const { return faulted_flag().load(std::memory_order_relaxed); }
  /// Set by the SIGBUS handler when a read hits a page the file no longer holds.
  const std::atomic<bool>& faulted_flag() const;
  /// faulted(), or the file's size or modification time differ from when it was mapped (a truncation, a write, a
  /// truncation followed by growth).
  bool changed() const;
  /// Throws Error "<name>: changed while in use (...)" when changed().
  void check() const;
  const std::string& name() const { return name_; }

 private:
  int slot_ = -1;
  int fd_ = -1;
  struct stat as_mapped_ {};
  std::string name_;
};

/// Calls check() of every watch whose mapping overlaps [p, p + bytes) (none: nothing).
void check_mappings(const void* p, size_t bytes);

MIPCAST_API_END
}  // namespace mipcast
