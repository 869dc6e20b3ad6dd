#pragma once
// Opening a volume for the commands, the server and --mpi: loading it with progress and its warnings, and the
// renderer of an input (a brick file mapped, a raw file mapped, layer by layer, whole, or out of core).
#include <functional>
#include <memory>
#include <string>

#include "mipcast/io.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "mipcast/window.hpp"
#include "options.hpp"

namespace mipcast::cli {

/// What render and rotate draw with: this process's renderer, or with --mpi the renderer of this rank's part of
/// the volume, whose frames every rank renders together and rank 0 receives composed.
class Scene {
 public:
  virtual ~Scene() = default;
  /// Makes the views (of the whole volume's geometry).
  virtual const Renderer& renderer() const = 0;
  /// Every rank calls it for the same frames; the image is the whole's on rank 0 and empty elsewhere.
  virtual RenderResult render(const View& v) = 0;
  /// The same for volume rendering.
  virtual ColorResult render_vrt(const View& v, const VrtParams& p) = 0;
  /// Whether this process writes the outputs and prints the results (rank 0).
  virtual bool root() const { return true; }
};
/// Throws Error naming `path` when its directory does not exist.
void check_output_dir(const std::string& path);
/// A warning on stderr when a preset (HU) is asked for a volume whose values do not look like a CT's.
void warn_preset(const RenderOptions& r, const std::string& input, const VolumeInfo& vol);
/// Loads the input with a spinner, printing its warnings.
Loaded load(const InputOptions& in);
/// The same with the load options given (from in.to_load_options()).
Loaded load(const InputOptions& in, const LoadOptions& opt);
/// `o` with a progress bar for bricking, labelled `label`.
RendererOptions with_bricking_progress(RendererOptions o, const std::string& label);
/// The renderer of `vol` (moved in), with a bricking progress bar.
std::unique_ptr<Renderer> make_renderer(Volume&& vol, const RendererOptions& o);
/// The renderer of `in`: a brick file mapped (bricked levels), anything else loaded and bricked. `check` sees the
/// volume's description first; `load_s` is set to the time until bricking (or mapping) starts.
std::unique_ptr<Renderer> open_renderer(const InputOptions& in, const RendererOptions& o,
                                        const std::function<void(const VolumeInfo&)>& check, double& load_s);
/// The display window of `img`: r.preset, r.window, or the default window of the image (said on stderr if `say`).
Window display_window(const RenderOptions& r, const Image& img, const VolumeInfo& vol, bool say = true);
/// The reader's warnings about the data (uneven slice gaps, gantry tilt...), one line each: kept under --quiet.
void print_warnings(const InputOptions& in, const LoadInfo& info);

}  // namespace mipcast::cli
