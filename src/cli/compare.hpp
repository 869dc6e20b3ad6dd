#pragma once
// mipcast compare: the quality report of cell-border against trilinear sampling (docs/quality.md).
#include <string>

#include "options.hpp"

namespace mipcast::cli {

int cmd_compare(const InputOptions& in, const RenderOptions& r, const std::string& against, int truth_oversample,
                const std::string& json);
/// compare --against trilinear:N: the oversampling N (1..kMaxOversample); throws Error naming --against.
int parse_against(const std::string& s);

}  // namespace mipcast::cli
