#include "mipcast/projection.hpp"

#include "mipcast/error.hpp"

namespace mipcast {

const char* mode_name(Mode m) {
  switch (m) {
    case Mode::Mip:
      return "mip";
    case Mode::MinIp:
      return "minip";
    case Mode::Aip:
      return "aip";
  }
  return "?";
}

Mode parse_mode(const std::string& s) {
  for (Mode m : {Mode::Mip, Mode::MinIp, Mode::Aip})
    if (s == mode_name(m)) return m;
  throw Error("mode", "unknown mode '" + s + "' (mip, minip, aip)");
}

}  // namespace mipcast
