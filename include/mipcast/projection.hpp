#pragma once
// The projection modes: how the samples of one ray become one pixel (docs/geometry.md).
#include <string>

namespace mipcast {

enum class Mode {
  Mip,    // maximum intensity projection: the largest sample
  MinIp,  // minimum intensity projection: the smallest sample
  Aip,    // average intensity projection: the mean of the samples
};

const char* mode_name(Mode m);  // "mip", "minip", "aip"
/// Parses a mode name; throws Error naming "mode" when it is unknown.
Mode parse_mode(const std::string& s);

}  // namespace mipcast
