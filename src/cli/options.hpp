#pragma once
// The command line's options and their parsing into the library's parameters, shared by the commands, the server
// and --mpi; and the command line's spelling of the library's errors.
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <exception>
#include <numeric>
#include <string>
#include <vector>

#include "mipcast/geometry.hpp"
#include "mipcast/io.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"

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
  std::string depth;   // render: the depth of each pixel's sample, OUT.npy
  std::string preset;  // --preset: a named CT window (excludes --window)
  std::string engine = "parallel";
  int block = 0, threads = 0;
  std::string simd;
  std::string path = "auto";  // --path: the engine path (docs/architecture.md)
  // --mode vrt (docs/vrt.md)
  std::string tf;  // a preset or a .json file (default: ct-bone for CT in HU, else mr-default)
  double tf_shift = 0, tf_scale = 1;
  std::string shading = "on";
  std::string background;  // R,G,B in 0..1 (default black)
  // --mode dmip, lmip, mida (docs/geometry.md, "Depth-enhanced projections")
  double depth_cue = 0.5;  // dmip
  std::string threshold;   // lmip, physical units (default: lmip_threshold)
  double mida_gamma = 0;   // mida
  bool vrt() const { return mode == "vrt"; }
  /// MIP, MinIP or AIP: the modes the projection engine renders (the others: modes.hpp).
  bool projection() const { return mode == "mip" || mode == "minip" || mode == "aip"; }
  /// A colour image (vrt, mida).
  bool colour() const { return mode == "vrt" || mode == "mida"; }
};

/// The view's mode of r: the projection's, MIP for the others (which take a MIP view's samples). Throws Error naming
/// "mode" when r.mode is none of them.
Mode view_mode(const RenderOptions& r);
/// The mode names, comma-separated.
std::string mode_list();
/// --background as R,G,B (default black).
std::array<float, 3> background_of(const RenderOptions& r);
/// --threshold, or its default for the volume: 150 for a CT in HU (contrast vessels), else the middle of its values.
double lmip_threshold(const RenderOptions& r, const VolumeInfo& info);

/// Render times in seconds.
struct Timing {
  std::vector<double> t;
  std::vector<std::pair<Path, int>> paths;  // frames per path that rendered them, in the order first met
  void add(double s, Path p) {
    t.push_back(s);
    for (auto& [q, n] : paths)
      if (q == p) return void(++n);
    paths.emplace_back(p, 1);
  }
  bool vrt = false;  // frames of the modes beyond the projections: the engine's ordered tiles, not a path
  /// A frame's path as reported ("reference" for the reference level, which has no paths).
  std::string path_label(Path p) const {
    return vrt ? (p == Path::Auto ? "ordered tiles" : "reference") : p == Path::Auto ? "reference" : path_name(p);
  }
  /// "tilted 24, planar 12".
  std::string paths_text() const {
    std::string s;
    for (const auto& [p, n] : paths) s += (s.empty() ? "" : ", ") + path_label(p) + " " + std::to_string(n);
    return s;
  }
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

/// Throws Error naming "frames" unless 1 <= frames <= max.
void check_frames(int frames, int max);
/// The renderer's options from the engine options of `r` (checked).
RendererOptions engine_options(const RenderOptions& r, const InputOptions& in);

/// `s` as a JSON string (quotes and backslashes escaped, control characters as spaces).
std::string json_string(const std::string& s);

/// `s` cut at each `sep` (an empty piece after a trailing one).
std::vector<std::string> split(const std::string& s, char sep);

// Option parsing helpers (throw Error naming the parameter as the library does, or the option where the library
// has none; the front end's table spells it).
/// A non-negative integer of at most 9 digits, the whole of `s`.
int64_t parse_integer(const std::string& opt, const std::string& s);
/// A finite number, the whole of `s`.
double parse_number(const std::string& opt, const std::string& s);
std::array<int64_t, 3> parse_int3(const std::string& opt, const std::string& s);
std::array<double, 3> parse_double3(const std::string& opt, const std::string& s);
void parse_size(const std::string& s, int& w, int& h);
void parse_window(const std::string& s, double& center, double& width);
/// The view options of `r` (zoom "fit" where r.zoom is empty and `fit_by_default`), parsed but not checked (the
/// library checks them); throws Error naming the parameter.
ViewParams view_params(const RenderOptions& r, bool fit_by_default = false);

/// The one-line message of what a command threw: an Error's, with a library parameter named by its flag
/// ("zoom" -> "--zoom: ..."), "out of memory" for std::bad_alloc, else what().
std::string error_message(const std::exception& e);
/// The transfer function presets, comma-separated.
std::string transfer_function_list();
/// The volume rendering parameters of --tf, --tf-shift, --tf-scale and --shading for a volume; `warning` gets the
/// transfer function's warning for it (empty when it suits).
VrtParams vrt_params(const RenderOptions& r, const VolumeInfo& info, std::string& warning);

}  // namespace mipcast::cli
