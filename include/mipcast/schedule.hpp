#pragma once
// How the fast engine computes an image. The algorithm (geometry.hpp, the reference renderer) is separate from
// its schedule: blocking, kernel, skipping, threads and the image exchange are independent switches, and the
// levels are named presets of them. Every schedule gives the reference image bit for bit.
#include <string>
#include <vector>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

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

/// How the blocks' samples are taken: one unit per path (docs/architecture.md). Every path that accepts a view gives
/// the reference image; Auto picks one by the rules of choose_path (src/render/paths.hpp, docs/performance.md).
enum class Path {
  Auto,
  Column,     // image columns along z at a fixed in-plane u (rotations about z at elevation 0): cell, parallel
  Tilted,     // principal axis x or y, rows at a fixed u: the column kernel's z window per plane; cell, parallel
  Steep,      // principal axis z: the block's planes swept row by row; cell, parallel
  Planar,     // each ray's segment through the block; cell, parallel
  Rays,       // each pixel's own ray through the block; cell, any camera (the perspective path)
  TriColumn,  // trilinear samples on vertical sample planes, by image columns; parallel
  Trilinear,  // each ray's trilinear samples through the block; any camera
};
const char* path_name(Path p);  // "auto", "column", "tilted", "steep", "planar", "rays", "tri-column", "trilinear"
/// Parses a path name; throws Error naming the path when it is unknown.
Path parse_path(const std::string& s);
/// Every path but Auto, in the order above.
std::vector<Path> all_paths();

/// How the engine computes an image; no switch changes the image.
struct Schedule {
  bool bricked = true;        // false: the reference renderer on the plain volume (the other switches unused)
  int block = kDefaultBlock;  // block edge in cells (voxels); kMinBlock..kMaxBlock
  bool simd = true;           // SIMD kernels (false: scalar loops)
  bool skipping = true;       // blocks ordered by their bound; blocks and rays that cannot change a pixel skipped
  int threads = 1;            // workers taking blocks from a queue into private images (0: all cores)
  bool exchange = true;       // workers take each other's images halfway through the queue (skipping modes)
  Path path = Path::Auto;     // how blocks are cast; a forced path that cannot serve a view makes its render fail
};

/// The schedule a level names: simple = not bricked; blocked = bricked, scalar, no skipping, 1 thread;
/// superscalar = + SIMD; skipping = + skipping; parallel = + `threads` workers and the exchange.
Schedule schedule_of(EngineLevel level, int block, int threads);
/// Throws Error naming "threads", or "block" for a bricked schedule, when one is out of range.
void check_schedule(const Schedule& s);

/// Names of the SIMD targets this machine supports and the kernels were built for, best first.
std::vector<std::string> simd_targets();

MIPCAST_API_END
}  // namespace mipcast
