#include "mipcast/volume.hpp"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <limits>
#include <sstream>

#include "mipcast/error.hpp"

namespace mipcast {

size_t available_memory() {
  std::ifstream in("/proc/meminfo");
  std::string key;
  size_t kb = 0;
  std::string unit;
  while (in >> key >> kb >> unit) {
    if (key == "MemAvailable:") return kb * 1024;
  }
  long pages = sysconf(_SC_AVPHYS_PAGES);
  long page = sysconf(_SC_PAGESIZE);
  if (pages > 0 && page > 0) return size_t(pages) * size_t(page);
  return size_t(8) << 30;
}

VolumeInfo volume_info(const Volume& v) {
  VolumeInfo i;
  i.dims = v.dims;
  i.spacing = v.spacing;
  i.type = v.type;
  i.map = v.map;
  i.min_raw = v.min_raw;
  i.max_raw = v.max_raw;
  return i;
}

const char* type_name(ValueType t) { return t == ValueType::I16 ? "int16" : "uint16"; }

void check_dims(const std::string& name, const std::array<int64_t, 3>& d, size_t bytes_per_voxel, size_t memory_limit) {
  std::ostringstream dims;
  dims << d[0] << "x" << d[1] << "x" << d[2];
  for (int a = 0; a < 3; ++a) {
    if (d[a] < 2) throw Error(name + ": dims " + dims.str() + " invalid: every axis needs at least 2 voxels");
  }
  // Overflow-safe product: each axis <= 2^20 and <= 8 bytes a voxel keep the total below 2^64.
  constexpr int64_t kMaxAxis = int64_t(1) << 20;
  for (int a = 0; a < 3; ++a) {
    if (d[a] > kMaxAxis)
      throw Error(name + ": dims " + dims.str() + " absurd: an axis exceeds " + std::to_string(kMaxAxis) + " voxels");
  }
  const uint64_t bytes = uint64_t(d[0]) * d[1] * d[2] * bytes_per_voxel;
  const size_t limit = memory_limit ? memory_limit : available_memory();
  if (bytes > limit) {
    std::ostringstream msg;
    msg << name << ": dims " << dims.str() << " need " << bytes << " bytes, more than the memory limit of " << limit
        << " bytes";
    throw MemoryError(msg.str());
  }
}

void Volume::allocate(const std::string& name, size_t memory_limit) {
  check_dims(name, dims, sizeof(uint16_t), memory_limit);
  // Reserved first, so that its pages can be asked for before they are first touched: as huge pages where the
  // system gives them, and all at once (one system call, not a page fault per page, which costs more on a virtual
  // machine; a kernel before Linux 5.14 refuses it, and the pages fault in as before).
  raw = std::vector<uint16_t>();
  raw.reserve(voxel_count());
  const uintptr_t begin = reinterpret_cast<uintptr_t>(raw.data()), end = begin + voxel_count() * sizeof(uint16_t);
  const uintptr_t huge = uintptr_t(2) << 20, a = (begin + huge - 1) / huge * huge, b = end / huge * huge;
  if (b > a) madvise(reinterpret_cast<void*>(a), b - a, MADV_HUGEPAGE);
#ifdef MADV_POPULATE_WRITE
  const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  madvise(reinterpret_cast<void*>(begin / page * page), (end + page - 1) / page * page - begin / page * page,
          MADV_POPULATE_WRITE);
#endif
  raw.resize(voxel_count());
}

void Volume::update_range() {
  if (raw.empty()) {
    min_raw = max_raw = 0;
    return;
  }
  uint16_t lo = 65535, hi = 0;
  for (const uint16_t r : raw) {  // two plain reductions: vectorised, unlike std::minmax_element
    lo = std::min(lo, r);
    hi = std::max(hi, r);
  }
  min_raw = lo;
  max_raw = hi;
}

void make_unsigned(Volume& v) {
  if (v.type != ValueType::I16) return;
  v.update_range();
  if (v.min_raw < 32768) throw Error("volume", "has negative values: it cannot be stored as uint16");
  for (uint16_t& r : v.raw) r ^= 0x8000;
  v.type = ValueType::U16;
  v.update_range();
}

}  // namespace mipcast
