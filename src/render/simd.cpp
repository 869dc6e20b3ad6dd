// Run-time SIMD target selection (Highway).
#include <hwy/targets.h>

#include "mipcast/engine.hpp"
#include "mipcast/error.hpp"
#include "src/render/segment.hpp"

namespace mipcast {

std::string simd_target() { return simd_target_name(); }

std::vector<std::string> supported_simd_targets() {
  std::vector<std::string> out;
  for (int64_t t : hwy::SupportedAndGeneratedTargets()) out.push_back(hwy::TargetName(t));
  return out;
}

void force_simd_target(const std::string& name) {
  if (name.empty()) {
    hwy::SetSupportedTargetsForTest(0);
    hwy::GetChosenTarget().Update(hwy::SupportedTargets());
    return;
  }
  hwy::SetSupportedTargetsForTest(0);
  for (int64_t t : hwy::SupportedAndGeneratedTargets()) {
    if (name == hwy::TargetName(t)) {
      hwy::SetSupportedTargetsForTest(t);
      hwy::GetChosenTarget().Update(hwy::SupportedTargets());
      return;
    }
  }
  std::string list;
  for (const auto& n : supported_simd_targets()) list += (list.empty() ? "" : ", ") + n;
  throw Error("--simd: target '" + name + "' is not available here (" + list + ")");
}

}  // namespace mipcast
