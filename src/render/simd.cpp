// The SIMD targets this machine can run.
#include <hwy/targets.h>

#include "mipcast/schedule.hpp"

namespace mipcast {

std::vector<std::string> simd_targets() {
  std::vector<std::string> out;
  for (int64_t t : hwy::SupportedAndGeneratedTargets()) out.push_back(hwy::TargetName(t));
  return out;
}

}  // namespace mipcast
