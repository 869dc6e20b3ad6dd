#pragma once
// The renderer: one bricked volume, views of it, and renders of those views (docs/api.md). Construction
// bricks the volume once; render() is const and may be called from several threads at once.
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "mipcast/depth.hpp"
#include "mipcast/error.hpp"
#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/image.hpp"
#include "mipcast/projection.hpp"
#include "mipcast/schedule.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// A caller's buffer as one part of a volume (Renderer::from_parts).
struct BufferPart {
  VolumeBuffer buffer;
  PartPlace place;  // whole_dims 0: the whole volume
  /// The buffer is a read-only private mapping of a file: its pages may leave the mapping as they are bricked
  /// (a later read maps them again), so they do not stay resident beside the bricks.
  bool file_mapping = false;
};

struct RendererOptions {
  RendererOptions() = default;
  RendererOptions(EngineLevel l, int block_edge = kDefaultBlock, int workers = 0)
      : level(l), block(block_edge), threads(workers) {}
  EngineLevel level = EngineLevel::Parallel;
  int block = kDefaultBlock;  // block edge in cells (voxels); kMinBlock..kMaxBlock
  int threads = 0;            // workers of the parallel level; 0: all cores
  /// When set, used instead of the level's schedule (to measure or test each switch alone).
  std::optional<Schedule> schedule;
  /// Forces a path (Schedule::path) on the level's schedule or the one above; Auto leaves the schedule's.
  Path path = Path::Auto;
  /// The SIMD target of the kernels ("AVX3", "AVX2", ...: one of simd_targets()); "": the best one.
  std::string simd_target;
  /// Most bytes the bricked volume may take; 0: the machine's available memory.
  size_t memory_limit = 0;
  /// Called on the constructing thread while the volume is bricked, with the fraction done (0..1).
  std::function<void(double)> progress;
};

/// The schedule renderers with `opt` use: opt.schedule when set, else the level's, with opt.path when it names one.
Schedule resolve_schedule(const RendererOptions& opt);
/// Checks `opt` (its block and threads, whatever the level, and the resolved schedule) as a renderer's construction
/// does, before any work: throws Error naming "threads", "block", "path" or "simd target".
void check_renderer_options(const RendererOptions& opt);

/// A checked view of one renderer's volume (made by Renderer::view).
class View {
 public:
  int width() const { return setup_.width; }
  int height() const { return setup_.height; }
  const ViewParams& params() const { return params_; }
  /// The fixed-point view definition (docs/geometry.md).
  const ViewSetup& setup() const { return setup_; }

 private:
  friend class Renderer;
  ViewParams params_;
  ViewSetup setup_;
  const void* owner_ = nullptr;
};

/// Per-call settings of a render.
struct RenderControl {
  int threads = 0;                            // 0: the renderer's setting; else 1..kMaxThreads workers for this call
  const std::atomic<bool>* cancel = nullptr;  // when it becomes true the render stops with CancelledError
};

struct RenderStats {
  uint64_t samples = 0;         // samples handed to the kernels (tilted views: those the kernels took)
  uint64_t blocks_cast = 0;     // blocks whose rays were cast
  uint64_t blocks_skipped = 0;  // blocks that could not change a pixel (or held no sample of the view)
  double seconds = 0;           // wall time of the render
  Path path = Path::Auto;       // the path that cast the blocks (Auto: the reference level, which has none)
};

/// The accumulators of a render before they become pixels, so that renders of parts of one volume (or of one
/// volume's blocks on several machines) compose into the whole's image: compose() them in any order, then
/// Renderer::finish. Each mode keeps its own accumulators, width * height of them by rows: for MIP and MinIP the
/// extreme raw sample of each pixel (no sample: 0 for MIP, 65535 for MinIP); for AIP the sum of each pixel's raw
/// samples and their count.
struct PartialImage {
  Mode mode = Mode::Mip;
  int width = 0, height = 0;
  std::vector<uint16_t> extreme;  // MIP, MinIP
  std::vector<SumCount> sums;     // AIP
  RenderStats stats;              // what the render did
};
/// Takes `other` into `into` (same mode and size, else Error naming the partial image).
void compose(PartialImage& into, const PartialImage& other);
/// The bytes of one accumulator of mode m, and those of a partial image's accumulators (to send them elsewhere).
size_t accumulator_size(Mode m);
std::span<std::byte> accumulator_bytes(PartialImage& p);
/// into[i] = compose(into[i], from[i]) for n accumulators of mode m given as bytes (e.g. by a reduction across
/// machines; any order of merges gives the same image).
void merge_accumulators(Mode m, const void* from, void* into, size_t n);

/// What a renderer of a part of a volume needs to know of the whole: where the part sits, and the whole's range
/// of raw values (which decides the pixels without samples and which blocks can be skipped).
struct PartOf {
  PartPlace place;
  uint16_t min_raw = 0, max_raw = 0;
  /// For volume rendering in parts: the whole's planes own[0]..own[1] (inclusive, on the block grid or the whole's
  /// last plane) along `own_axis` are the ones this renderer renders; the part's planes beyond them, a block layer
  /// on each side where the whole has one, only give the gradients at its boundaries. -1: it renders the whole part
  /// (projections need that).
  int own_axis = -1;
  std::array<int64_t, 2> own{0, 0};
};
/// The blocks of edge `block` along an axis of `planes` voxel planes (one voxel of overlap: ceil((planes - 1) /
/// block), at least 1).
int64_t block_layers(int64_t planes, int block);
/// The first and last plane (inclusive) along `axis` of each of `parts` parts of a volume of `dims` that renderers
/// with `opt` can render separately (each boundary on the block grid, neighbours sharing their boundary plane),
/// with equal numbers of block layers (the first parts get one more when they do not divide evenly). Throws
/// Error naming "parts" when there are more parts than block layers.
std::vector<std::array<int64_t, 2>> split_planes(const std::array<int64_t, 3>& dims, int axis, int parts,
                                                 const RendererOptions& opt);

/// The floor a MIP frame of `vol` is compared with (`mipcast bench`): the best of `repeats` streaming passes over its
/// voxels (a plain max along z with the best SIMD target's kernel) on `threads` workers, in milliseconds.
double streaming_pass_ms(const Volume& vol, int threads, int repeats);

struct RenderResult {
  Image image;
  RenderStats stats;
};

struct VrtParams;
struct ColorResult;
struct DmipParams;
struct LmipParams;
struct MidaParams;

/// The voxels missing from the first cell of an axis of `n` voxels in a volume reduced by `factor`
/// (Renderer::reduced): half of those that factor * ceil(n / factor) adds, rounded down.
int64_t reduced_pad(int64_t n, int factor);

class Renderer {
 public:
  /// Bricks `vol`, giving its memory back as it goes (the volume is moved in; the reference level keeps it).
  explicit Renderer(Volume&& vol, const RendererOptions& opt = {});
  /// Bricks a copy of `vol`; `vol` is not needed afterwards.
  explicit Renderer(const Volume& vol, const RendererOptions& opt = {});
  /// Bricks straight from a caller's buffer (no intermediate copy of the volume).
  explicit Renderer(const VolumeBuffer& buf, const RendererOptions& opt = {});
  /// Bricks `part`, the voxels of a larger volume placed as `whole` says (a box from split_planes). info() and
  /// view() describe the whole; render_partial() gives this part's share of the whole's image. Needs a bricked
  /// level. Throws Error naming "part" when the part is not on the block grid or its values exceed the whole's.
  Renderer(Volume&& part, const PartOf& whole, const RendererOptions& opt = {});
  ~Renderer();
  Renderer(Renderer&&) noexcept;
  Renderer& operator=(Renderer&&) noexcept;

  const VolumeInfo& info() const;
  /// Resolves defaults and checks `p` against this volume; throws Error naming the parameter.
  View view(const ViewParams& p) const;
  /// Throws Error when `v` was made by another renderer, CancelledError when cancelled.
  RenderResult render(const View& v, const RenderControl& c = {}) const;
  /// Renders into `out` (raw values, row 0 at the top, width * height of them; out.size() must be at least that).
  RenderStats render_into(const View& v, std::span<uint16_t> out, const RenderControl& c = {}) const;

  /// A volume rendering of `v` (vrt.hpp; docs/geometry.md, "Volume rendering"): the same bits as
  /// render_vrt_reference. Throws Error naming the parameter when `p` is not valid.
  /// The depth of `projection`, this view's MIP or MinIP image (render(v)): per pixel the distance from the viewer
  /// of the sample that gave it (depth.hpp), the same as render_depth_reference. Throws Error naming "mode" for
  /// another mode and "image" when `projection` is not of the view's size.
  DepthImage depth(const View& v, const Image& projection, const RenderControl& c = {}) const;
  ColorResult render_vrt(const View& v, const VrtParams& p, const RenderControl& c = {}) const;
  /// The depth-enhanced projections of a MIP view `v` (enhanced.hpp; docs/geometry.md): the same bits as their
  /// references. `depth`, when given, gets each pixel's depth as the references define it. Throws Error naming the
  /// parameter, "mode" when the view's mode is not MIP, "part" for a renderer of a part of a volume.
  RenderResult render_dmip(const View& v, const DmipParams& p, const RenderControl& c = {},
                           DepthImage* depth = nullptr) const;
  RenderResult render_lmip(const View& v, const LmipParams& p, const RenderControl& c = {},
                           DepthImage* depth = nullptr) const;
  ColorResult render_mida(const View& v, const MidaParams& p, const RenderControl& c = {},
                          DepthImage* depth = nullptr) const;
  /// The accumulators of a render (for compose and finish); throws Error for AIP at the reference level.
  PartialImage render_partial(const View& v, const RenderControl& c = {}) const;
  /// The same into `out`, reusing its storage (a frame loop then allocates nothing).
  void render_partial(const View& v, PartialImage& out, const RenderControl& c = {}) const;
  /// The image of composed partial images of this renderer's volume (or of the whole it is a part of).
  Image finish(const PartialImage& p) const;
  /// The path that renders `v` (Auto at the reference level, which has none); throws Error naming the path when the
  /// schedule forces one that cannot serve the view.
  Path path(const View& v) const;

  /// Saves this renderer's bricked volume with its block bounds and `description` as a brick file (docs/brickfile.md),
  /// atomically; a bricked level of a whole volume. `progress` gets the fraction done.
  void save_bricks(const std::string& path, const std::string& description = "",
                   const std::function<void(double)>& progress = {}) const;
  /// A renderer of this volume with `factor` (2 or 4) times fewer voxels per axis, for quick previews: each voxel
  /// holds the largest (Mip), smallest (MinIp) or mean (Aip, rounded) raw value of the voxels of its cell, and its
  /// spacing is factor times larger. Along an axis of n voxels, cell c holds voxels factor * c - pad ..
  /// factor * (c + 1) - pad - 1 of those that exist, pad = reduced_pad(n, factor), so that the cells are centred on
  /// the volume's (within half a voxel when n is odd). A bricked level of a whole volume; throws Error naming
  /// "factor" when an axis would keep fewer than 2 voxels, or the mapped file's error when it changed while read.
  Renderer reduced(int factor, Mode mode, const RendererOptions& opt = {}) const;
  /// How many voxels hold each raw value: element v - info().min_raw for v in min_raw .. max_raw, each voxel counted
  /// once (e.g. the histogram under a transfer function editor). One pass over the bricks; a bricked level of a whole
  /// volume (Error naming "engine level" or "part" otherwise).
  std::vector<uint64_t> raw_histogram() const;
  /// A renderer of a brick file, mapped instead of loaded and bricked, after checking every checksum (opt.progress
  /// gets the fraction checked). The file's block edge replaces opt's. Throws Error naming the file.
  static Renderer open_bricks(const std::string& path, const RendererOptions& opt = {});
  /// Bricks a volume that comes one part at a time, so that it is never whole in memory: `next` fills `part` and
  /// `place` with the next part and returns true, or returns false once all are given. Each part is a box of the
  /// whole on opt's block grid (as from split_planes, neighbours sharing their boundary plane); the parts must cover
  /// the whole. Signed parts without a negative value anywhere give
  /// an unsigned volume, as a whole load does. Needs a bricked level; throws Error naming "part".
  static Renderer from_parts(const std::function<bool(Volume& part, PartPlace& place)>& next,
                             const RendererOptions& opt = {});
  /// The same from caller's buffers (each must stay valid until `next` is called again).
  static Renderer from_parts(const std::function<bool(BufferPart& part)>& next, const RendererOptions& opt = {});
  /// The description saved with the brick file this renderer opened ("" otherwise).
  const std::string& description() const;

  const Schedule& schedule() const;
  int threads() const;
  std::string simd_target() const;
  double bricking_seconds() const;

 private:
  struct Impl;
  explicit Renderer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

MIPCAST_API_END
}  // namespace mipcast
