#pragma once
#include <cstdint>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// A rendered projection: raw (biased) 16-bit pixel values, row 0 at the top, plus the volume's value
/// type and mapping so that pixels can be reported in physical units.
struct Image {
  int width = 0, height = 0;
  ValueType type = ValueType::U16;
  ValueMap map;
  std::vector<uint16_t> raw;

  int32_t bias() const { return type == ValueType::I16 ? 32768 : 0; }
  int32_t value(int c, int r) const { return int32_t(raw[size_t(r) * width + c]) - bias(); }
  uint16_t& at(int c, int r) { return raw[size_t(r) * width + c]; }
};

/// An image for volume `v`, every pixel set to the volume's minimum (the value of a pixel with no sample).
Image blank_image(const Volume& v, int width, int height);

MIPCAST_API_END
}  // namespace mipcast
