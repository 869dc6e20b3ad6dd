#pragma once
// The fast engine behind Renderer (include/mipcast/renderer.hpp): block-based ray casting over a bricked copy of
// the volume, for every projection mode, with the schedule's switches (schedule.hpp).
#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "mipcast/enhanced.hpp"
#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/image.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/schedule.hpp"
#include "mipcast/volume.hpp"
#include "mipcast/vrt.hpp"
#include "src/render/bricks.hpp"
#include "src/render/segment.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

using EngineOptions = RendererOptions;
struct Subcells;

/// What one render did (summed over its workers).
struct RenderCounters {
  std::atomic<uint64_t> samples{0}, blocks_cast{0}, blocks_skipped{0};
  Path path = Path::Auto;  // the path that cast the blocks (Auto: the reference level)
};

/// Renders views of one volume. Construction bricks the volume (once); render() is const and may be called
/// from several threads at once.
class Engine {
 public:
  /// Bricks `vol`, giving its memory back while bricking; the Simple level keeps it.
  Engine(Volume&& vol, const EngineOptions& opt);
  /// Bricks a copy (the Simple level copies `vol`).
  Engine(const Volume& vol, const EngineOptions& opt);
  /// Bricks a caller's buffer (the Simple level converts it to a Volume).
  Engine(const VolumeBuffer& buf, const EngineOptions& opt);
  /// Bricks a part of a larger volume (a bricked level only); info() describes the whole.
  Engine(Volume&& part, const PartOf& whole, const EngineOptions& opt);
  /// Takes bricks made before (a brick file's); their block edge replaces the options'. The Simple level
  /// reassembles the volume from them.
  Engine(BrickedVolume&& bricks, const VolumeInfo& info, const EngineOptions& opt);
  ~Engine();
  Image render(const ViewSetup& view) const { return render(view, 0); }
  /// The same with `threads` workers for this call (0: the schedule's setting, 1..kMaxThreads).
  Image render(const ViewSetup& view, int threads) const;
  /// Into `out` (width * height raw values); counters and cancellation optional.
  void render_into(const ViewSetup& view, int threads, uint16_t* out, RenderCounters* counters,
                   const std::atomic<bool>* cancel) const;
  /// The accumulators instead of the pixels (out: mode, size and storage set here).
  void render_partial(const ViewSetup& view, int threads, PartialImage& out, RenderCounters* counters,
                      const std::atomic<bool>* cancel) const;
  Image finish(const PartialImage& p) const;
  /// The depth of `image` (this view's MIP or MinIP; docs/geometry.md, "Depth") into `out` (width * height): the
  /// same bits as render_depth_reference.
  void render_depth(const ViewSetup& view, const uint16_t* image, int threads, float* out,
                    const std::atomic<bool>* cancel = nullptr) const;
  /// Volume rendering (docs/geometry.md): the same bits as render_vrt_reference, in tiles front to back.
  void render_vrt(const ViewSetup& view, const VrtParams& p, int threads, ColorImage& out, RenderCounters* counters,
                  const std::atomic<bool>* cancel) const;
  /// The depth-enhanced projections (enhanced.hpp): the same bits as their references. `depth` optional.
  void render_dmip(const ViewSetup& view, const DmipParams& p, int threads, Image& out, DepthImage* depth,
                   RenderCounters* counters, const std::atomic<bool>* cancel) const;
  void render_lmip(const ViewSetup& view, const LmipParams& p, int threads, Image& out, DepthImage* depth,
                   RenderCounters* counters, const std::atomic<bool>* cancel) const;
  void render_mida(const ViewSetup& view, const MidaParams& p, int threads, ColorImage& out, DepthImage* depth,
                   RenderCounters* counters, const std::atomic<bool>* cancel) const;
  const EngineOptions& options() const { return opt_; }
  const Schedule& schedule() const { return sched_; }
  const VolumeInfo& info() const { return info_; }
  SimdTarget target() const { return target_; }
  double bricking_seconds() const { return brick_seconds_; }
  void set_bricking_seconds(double s) { brick_seconds_ = s; }
  /// The bricked volume (a bricked level only).
  const BrickedVolume& bricks() const { return bricks_; }
  int threads() const;
  /// The path that renders `view` (choose_path; Auto at the reference level); throws Error naming the path when the
  /// schedule forces one that cannot serve the view.
  Path path_for(const ViewSetup& view) const;

 private:
  struct Scratch;    // workers' images kept between renders
  struct Residency;  // out of core: the mapped blocks cast lately, given back past a budget
  template <class R, class P>
  friend struct Render;
  template <class R>
  void run(const ViewSetup& view, int nthreads, uint16_t* out, typename R::Acc* acc, RenderCounters* counters,
           const std::atomic<bool>* cancel) const;
  EngineOptions opt_;
  Schedule sched_;
  SimdTarget target_;
  VolumeInfo info_;
  std::optional<Volume> plain_;  // the Simple level's volume
  BrickedVolume bricks_;
  std::vector<size_t> order_max_, order_min_;  // blocks in decreasing max, increasing min (skipping)
  std::vector<size_t> order_plain_;            // storage order
  double brick_seconds_ = 0;
  std::unique_ptr<Scratch> scratch_;
  /// What volume rendering derives from the bricks once (its value ranges of sub-blocks), made on first use.
  struct Derived {
    std::once_flag once;
    std::shared_ptr<const void> data;
  };
  std::unique_ptr<Derived> vrt_derived_ = std::make_unique<Derived>();
  /// A part's block layers along own_axis_ that volume rendering renders (PartOf::own); -1: all it stores.
  int own_axis_ = -1;
  std::array<int64_t, 2> own_layers_{0, 0};
  void check_projection_part() const;
  void check_whole(const char* what) const;         // throws Error naming "part" for a part of a volume
  std::function<void(size_t)> block_reads() const;  // note_read out of core, else empty
  /// walk_blocks (ordered_walk.hpp) on this engine's bricks and sub-blocks, then the brick file checked; what it did
  /// added to `counters`.
  template <class R, class Start, class Finish>
  void walk(const ViewSetup& view, int threads, RenderCounters* counters, const std::atomic<bool>* cancel,
            const Start& start, const Finish& finish) const;
  /// The sub-blocks' value ranges (subcells.hpp), made on first use.
  const Subcells& subcells(int nthreads) const;  // throws Error naming "part"
                                                 // when the part stores planes it does not own
  std::unique_ptr<Residency> residency_;
  /// Out of core: block b has been read (its pages are given back with the others past the budget); else nothing.
  void note_read(size_t b) const;
  Engine(Volume& vol, const EngineOptions& opt, bool consume,
         const PartOf* part = nullptr);  // consume: give vol's memory back
  void check_options();
  void check_render(const ViewSetup& view, int threads) const;  // throws Error naming the threads or the view
  void check_file() const;  // throws Error naming the brick file when it changed while mapped
  void build(const BrickSource& src, const std::function<void(double)>& progress);
  void store_by_rule();  // signed values without a negative one are stored unsigned (storage_type)
  void order_blocks();
};

MIPCAST_INTERNAL_END
}  // namespace mipcast
