#pragma once
// The fast engine: block-based ray casting over a bricked copy of the volume, for every projection mode. The
// algorithm (geometry.hpp, the reference renderer) is separate from its schedule: blocking, kernel, skipping,
// threads and the image exchange are independent switches, and the levels are named presets of them. Every
// schedule gives the reference image bit for bit.
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "mipcast/geometry.hpp"
#include "mipcast/image.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {

enum class EngineLevel {
  Simple,       // image-order ray casting over the plain volume (the reference renderer)
  Blocked,      // cache-sized blocks with one voxel of overlap; rays cast block by block
  Superscalar,  // + branch-free SIMD inner loop (Highway, dispatched at run time)
  Skipping,     // + blocks in decreasing order of max; rays and blocks that cannot raise a pixel are skipped
  Parallel,     // + worker threads taking blocks from a queue into private images, max-composed
};

const char* level_name(EngineLevel l);
EngineLevel parse_level(const std::string& s);  // throws Error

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

struct EngineOptions {
  EngineOptions() = default;
  EngineOptions(EngineLevel l, int block_edge = kDefaultBlock, int workers = 0)
      : level(l), block(block_edge), threads(workers) {}
  EngineLevel level = EngineLevel::Parallel;
  int block = kDefaultBlock;  // block edge in cells (voxels); 4..255
  int threads = 0;            // Parallel: 0 = all cores
  /// Called on the constructing thread while the volume is bricked, with the fraction done (0..1).
  std::function<void(double)> progress;
  /// When set, used instead of the level's schedule (to measure or test each switch alone).
  std::optional<Schedule> schedule;
};

/// Zero-filled memory straight from the operating system: a page costs nothing until it is written.
class ZeroBuffer {
 public:
  ZeroBuffer() = default;
  explicit ZeroBuffer(size_t elems);  // throws Error when the system refuses
  ZeroBuffer(ZeroBuffer&& o) noexcept { swap(o); }
  ZeroBuffer& operator=(ZeroBuffer&& o) noexcept {
    swap(o);
    return *this;
  }
  ZeroBuffer(const ZeroBuffer&) = delete;
  ZeroBuffer& operator=(const ZeroBuffer&) = delete;
  ~ZeroBuffer();
  uint16_t* data() { return p_; }
  const uint16_t* data() const { return p_; }
  size_t size() const { return n_; }

 private:
  void swap(ZeroBuffer& o) noexcept {
    std::swap(p_, o.p_);
    std::swap(n_, o.n_);
  }
  uint16_t* p_ = nullptr;
  size_t n_ = 0;
};

/// The volume stored as contiguous blocks of (B+1)^3 voxels (one voxel of overlap), with each block's min and max.
/// Inside a block z is the fastest axis, then y, then x (z lines are contiguous: see docs/performance.md).
struct BrickedVolume {
  int B = 0;
  std::array<int64_t, 3> dims{}, nblocks{};
  std::array<double, 3> spacing{};
  size_t block_elems = 0;  // (B+1)^3
  ZeroBuffer data;         // the blocks; the parts of edge blocks outside the volume stay zero (and unwritten)
  std::vector<uint16_t> block_min, block_max;
  uint16_t min_raw = 0, max_raw = 0;
  int32_t bias = 0;  // raw = value + bias

  /// `progress` (optional) is called on this thread with the fraction done.
  static BrickedVolume build(const Volume& v, int B, const std::function<void(double)>& progress = {});
  /// The same, giving the volume's memory back while bricking (the peak stays near the size of the blocks);
  /// `v.raw` is empty afterwards.
  static BrickedVolume build_consuming(Volume& v, int B, const std::function<void(double)>& progress = {});
  size_t block_index(int64_t bx, int64_t by, int64_t bz) const {
    return size_t((bz * nblocks[1] + by) * nblocks[0] + bx);
  }

 private:
  static BrickedVolume build_impl(Volume& v, int B, bool consume, const std::function<void(double)>& progress);
};

/// Renders views of one volume. Construction bricks the volume (once); render() is const and may be called
/// from several threads at once. The Simple level renders from `vol`, which must then outlive the engine.
class Engine {
 public:
  Engine(const Volume& vol, const EngineOptions& opt);
  /// For the block-based levels: bricks `vol` while giving its memory back (vol.raw is empty afterwards).
  /// The Simple level keeps using `vol`, which must then outlive the engine.
  static std::unique_ptr<Engine> consuming(Volume& vol, const EngineOptions& opt);
  ~Engine();
  Image render(const ViewSetup& view) const { return render(view, 0); }
  /// The same with `threads` workers for this call (0: the schedule's setting, 1..1024).
  Image render(const ViewSetup& view, int threads) const;
  const EngineOptions& options() const { return opt_; }
  const Schedule& schedule() const { return sched_; }
  double bricking_seconds() const { return brick_seconds_; }
  int threads() const;

 private:
  struct Scratch;  // workers' images kept between renders
  template <class R>
  friend struct Render;
  EngineOptions opt_;
  Schedule sched_;
  const Volume* plain_ = nullptr;
  ValueType type_;
  ValueMap map_;
  BrickedVolume bricks_;
  std::vector<size_t> order_max_, order_min_;  // blocks in decreasing max, increasing min (skipping)
  std::vector<size_t> order_plain_;            // storage order
  double brick_seconds_ = 0;
  std::unique_ptr<Scratch> scratch_;
  Engine(const Volume& vol, const EngineOptions& opt, bool consume);
};

/// out[i] = max(out[i], src[i]) (min_into: min) for i < n, with the dispatched SIMD target.
void max_into(const uint16_t* src, uint16_t* out, size_t n);
void min_into(const uint16_t* src, uint16_t* out, size_t n);

/// The SIMD target the kernels run on ("AVX3", "AVX2", "SSE4", ...).
std::string simd_target();
/// Names of the SIMD targets this machine supports, best first.
std::vector<std::string> supported_simd_targets();
/// Restricts run-time dispatch to the named target (for tests and benchmarks); "" restores the default.
void force_simd_target(const std::string& name);  // throws Error

}  // namespace mipcast
