#pragma once
#include <algorithm>
#include <array>
#include <chrono>
#include <functional>
#include <memory>
#include <numeric>
#include <optional>
#include <string>
#include <vector>

#include "mipcast/geometry.hpp"
#include "mipcast/io.hpp"
#include "mipcast/renderer.hpp"

namespace mipcast::cli {

/// Options shared by the commands that read a volume.
struct InputOptions {
  std::vector<std::string> inputs;
  std::string raw_dims, raw_type, spacing, series;
  std::string memory_limit;  // --memory-limit MiB (default: the memory the machine has available)
  LoadOptions to_load_options() const;
  size_t memory_limit_bytes() const;  // --memory-limit in bytes (0: none given)
};

struct RenderOptions {
  double azimuth = 0, elevation = 0, pixel_size = 0;
  std::string zoom;  // a factor, or "fit" (default: fit for render, 1 for rotate and bench)
  std::string mode = "mip";
  double slab = 0, slab_offset = 0;      // mm
  std::string crop;                      // X0,X1,Y0,Y1,Z0,Z1 voxel indices, inclusive
  double perspective = 0, distance = 0;  // field of view in degrees (0: parallel), eye distance in mm
  std::string sampling = "cell";         // cell or trilinear (docs/geometry.md)
  int oversample = 1;                    // trilinear: samples per smallest voxel spacing
  std::string size, window, output, values;
  std::string preset;  // --preset: a named CT window (excludes --window)
  std::string engine = "parallel";
  int block = 0, threads = 0;
  std::string simd;
};

/// One parsed command line.
struct Invocation {
  std::string command;  // info, render, rotate, bench, demo, compare, export, serve
  InputOptions in;
  RenderOptions r;
  int frames = 36;
  int repeats = 5;     // bench: repetitions of the thread-scaling measurement
  int fps = 12;        // rotate: frames per second of a movie
  bool quiet = false;  // --quiet: no progress, no chatter on stderr
  std::string dir;     // rotate: output directory or movie file; demo: output directory
  std::string json, block_sizes, csv;
  std::string modes;                    // bench --modes: projection variants compared frame by frame
  std::string elevations;               // bench --elevations: rotations at several elevations, frame by frame
  int port = 8080;                      // serve
  int ws_port = 0;                      // serve
  std::string bind = "127.0.0.1";       // serve
  bool mpi = false;                     // render, rotate, bench: every MPI rank renders its part (docs/distributed.md)
  std::string against = "trilinear:4";  // compare: the sampling compared with cell-border sampling
  int truth_oversample = 16;            // compare: oversampling of the high-accuracy truth
};

/// What render and rotate draw with: this process's renderer, or with --mpi the renderer of this rank's part of
/// the volume, whose frames every rank renders together and rank 0 receives composed.
class Scene {
 public:
  virtual ~Scene() = default;
  /// Makes the views (of the whole volume's geometry).
  virtual const Renderer& renderer() const = 0;
  /// Every rank calls it for the same frames; the image is the whole's on rank 0 and empty elsewhere.
  virtual RenderResult render(const View& v) = 0;
  /// Whether this process writes the outputs and prints the results (rank 0).
  virtual bool root() const { return true; }
};
/// Loads `in` (with `mpi`, this rank's part only) and bricks it; `check` is called with the whole volume's
/// description before bricking, to refuse a view before the work. Sets `load_s` to the loading time.
std::unique_ptr<Scene> open_scene(const InputOptions& in, const RendererOptions& o, bool mpi,
                                  const std::function<void(const VolumeInfo&)>& check, double& load_s);

/// Checks every option value of `inv` without touching any file; throws Error naming the option.
void check_options(const Invocation& inv);
/// check_options, then runs the command. Returns the exit code; throws Error.
int run_command(Invocation& inv);

int cmd_info(const InputOptions& in);
int cmd_render(const InputOptions& in, const RenderOptions& r, bool mpi = false);
int cmd_rotate(const InputOptions& in, const RenderOptions& r, int frames, const std::string& out, int fps,
               bool mpi = false);
int cmd_bench(const InputOptions& in, const RenderOptions& r, int frames, int repeats, const std::string& json,
              const std::string& block_sizes, const std::string& csv, const std::string& modes = "",
              const std::string& elevations = "");
int cmd_demo(const std::string& dir, int frames, const RenderOptions& engine);

int cmd_serve(const InputOptions& in, const RenderOptions& r, const std::string& bind, int port, int ws_port);
/// The server's answer to one GET target ("/api/render?size=8x8"), without a socket, over a small phantom (for the
/// fuzzer): the HTTP status (0: not tried, too slow), and the reply's body.
int answer_request(const std::string& target, std::string& body);
/// The server's reply to one WebSocket request message (`text`: sent as text), the same way (empty: superseded).
std::string answer_message(const std::string& message, bool text);

int cmd_compare(const InputOptions& in, const RenderOptions& r, const std::string& against, int truth_oversample,
                const std::string& json);
/// compare --against trilinear:N: the oversampling N (1..kMaxOversample); throws Error naming --against.
int parse_against(const std::string& s);

/// Render times in seconds.
struct Timing {
  std::vector<double> t;
  void add(double s) { t.push_back(s); }
  double min() const { return *std::min_element(t.begin(), t.end()); }
  double max() const { return *std::max_element(t.begin(), t.end()); }
  double avg() const { return std::accumulate(t.begin(), t.end(), 0.0) / double(t.size()); }
  double median() const {
    std::vector<double> s = t;
    std::sort(s.begin(), s.end());
    const size_t n = s.size();
    return n % 2 ? s[n / 2] : (s[n / 2 - 1] + s[n / 2]) / 2;
  }
};
double seconds_since(std::chrono::steady_clock::time_point t0);

// Shared by the commands (throw Error naming the option).
/// Throws Error naming "frames" unless 1 <= frames <= max.
void check_frames(int frames, int max);
/// Throws Error naming `path` when its directory does not exist.
void check_output_dir(const std::string& path);
/// A warning on stderr when a preset (HU) is asked for a volume whose values do not look like a CT's.
void warn_preset(const RenderOptions& r, const std::string& input, const VolumeInfo& vol);
/// The renderer's options from the engine options of `r` (checked).
RendererOptions engine_options(const RenderOptions& r, const InputOptions& in);
/// Loads the input with a spinner, printing its warnings.
Loaded load(const InputOptions& in);
/// The same with the load options given (from in.to_load_options()).
Loaded load(const InputOptions& in, const LoadOptions& opt);
/// `o` with a progress bar for bricking, labelled `label`.
RendererOptions with_bricking_progress(RendererOptions o, const std::string& label);
/// The renderer of `vol` (moved in), with a bricking progress bar.
std::unique_ptr<Renderer> make_renderer(Volume&& vol, const RendererOptions& o);
/// Whether the input is one brick file (.mipc, or a file with its signature).
bool brick_input(const InputOptions& in);
/// The renderer of `in`: a brick file mapped (bricked levels), anything else loaded and bricked. `check` sees the
/// volume's description first; `load_s` is set to the time until bricking (or mapping) starts.
std::unique_ptr<Renderer> open_renderer(const InputOptions& in, const RendererOptions& o,
                                        const std::function<void(const VolumeInfo&)>& check, double& load_s);
int cmd_brick(const InputOptions& in, const RenderOptions& r);
/// The display window of `img`: r.preset, r.window, or the default window of the image (said on stderr if `say`).
Window display_window(const RenderOptions& r, const Image& img, const VolumeInfo& vol, bool say = true);

/// `s` as a JSON string (quotes and backslashes escaped, control characters as spaces).
std::string json_string(const std::string& s);

// Option parsing helpers (throw Error naming the parameter as the library does, or the option where the library
// has none; the front end's table spells it).
/// A finite number, the whole of `s`.
double parse_number(const std::string& opt, const std::string& s);
std::array<int64_t, 3> parse_int3(const std::string& opt, const std::string& s);
std::array<double, 3> parse_double3(const std::string& opt, const std::string& s);
void parse_size(const std::string& s, int& w, int& h);
void parse_window(const std::string& s, double& center, double& width);
/// The view options of `r` (zoom "fit" where r.zoom is empty and `fit_by_default`), parsed but not checked (the
/// library checks them); throws Error naming the parameter.
ViewParams view_params(const RenderOptions& r, bool fit_by_default = false);

}  // namespace mipcast::cli
