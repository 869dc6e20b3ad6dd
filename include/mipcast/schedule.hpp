#pragma once
// How the fast engine computes an image. The algorithm (geometry.hpp, the reference renderer) is separate from
// its schedule: blocking, kernel, skipping, threads and the image exchange are independent switches, and the
// levels are named presets of them. Every schedule gives the reference image bit for bit.
#include <string>
#include <vector>

namespace mipcast {

enum class EngineLevel {
  Simple,       // image-order ray casting over the plain volume (the reference renderer)
  Blocked,      // cache-sized blocks with one voxel of overlap; rays cast block by block
  Superscalar,  // + branch-free SIMD inner loop (Highway, dispatched at run time)
  Skipping,     // + blocks in decreasing order of max; rays and blocks that cannot raise a pixel are skipped
  Parallel,     // + worker threads taking blocks from a queue into private images, max-composed
};

const char* level_name(EngineLevel l);
EngineLevel parse_level(const std::string& s);  // throws Error naming "engine level"

inline constexpr int kDefaultBlock = 48;  // measured: docs/performance.md

/// How the engine computes an image; no switch changes the image.
struct Schedule {
  bool bricked = true;        // false: the reference renderer on the plain volume (the other switches unused)
  int block = kDefaultBlock;  // block edge in cells (voxels); 4..255
  bool simd = true;           // SIMD kernels (false: scalar loops)
  bool skipping = true;       // blocks ordered by their bound; blocks and rays that cannot change a pixel skipped
  int threads = 1;            // workers taking blocks from a queue into private images (0: all cores)
  bool exchange = true;       // workers take each other's images halfway through the queue (skipping modes)
};

/// The schedule a level names: simple = not bricked; blocked = bricked, scalar, no skipping, 1 thread;
/// superscalar = + SIMD; skipping = + skipping; parallel = + `threads` workers and the exchange.
Schedule schedule_of(EngineLevel level, int block, int threads);

/// Names of the SIMD targets this machine supports and the kernels were built for, best first.
std::vector<std::string> simd_targets();

}  // namespace mipcast
