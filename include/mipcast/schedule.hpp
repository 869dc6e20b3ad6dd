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

inline constexpr int kDefaultBlock = 48;              // measured: docs/performance.md
inline constexpr int kMinBlock = 4, kMaxBlock = 255;  // block edges the bricks take (cells)
inline constexpr int kMaxThreads = 1024;

/// Whether `block` is a block edge in kMinBlock..kMaxBlock.
constexpr bool valid_block_edge(int block) { return block >= kMinBlock && block <= kMaxBlock; }
/// Throws Error naming "block" unless valid_block_edge(block).
void check_block_edge(int block);
/// Throws Error naming "threads" unless 0 <= threads <= kMaxThreads (0: all cores, or the renderer's setting).
void check_threads(int threads);

/// How the engine computes an image; no switch changes the image.
struct Schedule {
  bool bricked = true;        // false: the reference renderer on the plain volume (the other switches unused)
  int block = kDefaultBlock;  // block edge in cells (voxels); kMinBlock..kMaxBlock
  bool simd = true;           // SIMD kernels (false: scalar loops)
  bool skipping = true;       // blocks ordered by their bound; blocks and rays that cannot change a pixel skipped
  int threads = 1;            // workers taking blocks from a queue into private images (0: all cores)
  bool exchange = true;       // workers take each other's images halfway through the queue (skipping modes)
};

/// The schedule a level names: simple = not bricked; blocked = bricked, scalar, no skipping, 1 thread;
/// superscalar = + SIMD; skipping = + skipping; parallel = + `threads` workers and the exchange.
Schedule schedule_of(EngineLevel level, int block, int threads);
/// Throws Error naming "threads", or "block" for a bricked schedule, when one is out of range.
void check_schedule(const Schedule& s);

/// Names of the SIMD targets this machine supports and the kernels were built for, best first.
std::vector<std::string> simd_targets();

}  // namespace mipcast
