#pragma once
#include <filesystem>

namespace mipcast::fuzz {

/// Writes small valid inputs for every fuzz target into out/<target>/seed_N, in each target's byte layout
/// (fuzz_input.hpp). Returns the number of seeds written.
int write_seeds(const std::filesystem::path& out);

}  // namespace mipcast::fuzz
