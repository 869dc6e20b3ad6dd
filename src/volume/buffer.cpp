// Volumes in a caller's memory.
#include <cmath>
#include <cstring>

#include "mipcast/error.hpp"
#include "mipcast/renderer.hpp"

namespace mipcast {

const char* scalar_type_name(ScalarType t) {
  switch (t) {
    case ScalarType::U8:
      return "uint8";
    case ScalarType::I16:
      return "int16";
    case ScalarType::U16:
      return "uint16";
  }
  return "?";
}

size_t scalar_size(ScalarType t) { return t == ScalarType::U8 ? 1 : 2; }

void check_buffer(const VolumeBuffer& b) {
  if (b.type != ScalarType::U8 && b.type != ScalarType::I16 && b.type != ScalarType::U16)
    throw Error("volume buffer", "unknown element type");
  check_dims("volume buffer", b.dims, 0);
  for (int a = 0; a < 3; ++a)
    if (!(b.spacing[a] > 0) || !(b.spacing[a] < 1e6)) throw Error("spacing", "must be in (0, 1e6) mm on every axis");
  const size_t need = size_t(b.dims[0]) * size_t(b.dims[1]) * size_t(b.dims[2]) * scalar_size(b.type);
  if (!b.data) throw Error("volume buffer", "no data");
  if (!std::isfinite(b.map.slope) || b.map.slope == 0 || !std::isfinite(b.map.intercept))
    throw Error("value map", "slope must be finite and non-zero, intercept finite");
  if (b.bytes < need)
    throw Error("volume buffer",
                "holds " + std::to_string(b.bytes) + " bytes, its dims and type need " + std::to_string(need));
}

Volume to_volume(const VolumeBuffer& b, size_t memory_limit) {
  check_buffer(b);
  Volume v;
  v.dims = b.dims;
  v.spacing = b.spacing;
  v.type = b.type == ScalarType::I16 ? ValueType::I16 : ValueType::U16;
  v.map = b.map;
  v.allocate("volume buffer", memory_limit);
  const size_t n = v.voxel_count();
  if (b.type == ScalarType::U16) {
    std::memcpy(v.raw.data(), b.data, n * 2);
  } else if (b.type == ScalarType::I16) {
    const int16_t* p = static_cast<const int16_t*>(b.data);
    for (size_t i = 0; i < n; ++i) v.raw[i] = uint16_t(int32_t(p[i]) + 32768);
  } else {
    const uint8_t* p = static_cast<const uint8_t*>(b.data);
    for (size_t i = 0; i < n; ++i) v.raw[i] = p[i];
  }
  v.update_range();
  return v;
}

}  // namespace mipcast
