#pragma once
// The projection modes: how the samples of one ray become one pixel (docs/geometry.md).
#include <cstddef>
#include <cstdint>
#include <string>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

enum class Mode {
  Mip,    // maximum intensity projection: the largest sample
  MinIp,  // minimum intensity projection: the smallest sample
  Aip,    // average intensity projection: the mean of the samples
};

const char* mode_name(Mode m);  // "mip", "minip", "aip"
/// Parses a mode name; throws Error naming "mode" when it is unknown.
Mode parse_mode(const std::string& s);

/// AIP's accumulator of one pixel: the exact sum of its raw samples and their count.
struct SumCount {
  uint64_t sum = 0;
  uint64_t count = 0;
};

MIPCAST_API_END
}  // namespace mipcast
