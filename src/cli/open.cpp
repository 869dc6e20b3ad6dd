#include "open.hpp"

#include <chrono>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "mipcast/error.hpp"
#include "progress.hpp"

namespace fs = std::filesystem;

namespace mipcast::cli {

/// `o` with a progress bar for bricking (the bar lives as long as the callback).
RendererOptions with_bricking_progress(RendererOptions o, const std::string& label) {
  auto bar = std::make_shared<ProgressBar>(label);
  o.progress = [bar](double f) {
    bar->update(f);
    if (f >= 1) bar->done();
  };
  return o;
}

void print_warnings(const InputOptions& in, const LoadInfo& info) {
  for (const auto& w : info.warnings) std::cerr << "mipcast: warning: " << in.inputs.front() << ": " << w << "\n";
}

/// Builds the renderer, which takes over the volume (bricking gives its memory back as it goes).
std::unique_ptr<Renderer> make_renderer(Volume&& vol, const RendererOptions& o) {
  auto e = std::make_unique<Renderer>(std::move(vol), with_bricking_progress(o, "bricking"));
  if (e->schedule().bricked)
    chatter() << "bricked into " << e->schedule().block << "^3 blocks in " << std::fixed << std::setprecision(2)
              << e->bricking_seconds() * 1e3 << " ms; engine " << level_name(o.level) << ", " << e->threads()
              << " thread(s), SIMD " << e->simd_target() << "\n";
  return e;
}

std::unique_ptr<Renderer> open_renderer(const InputOptions& in, const RendererOptions& o,
                                        const std::function<void(const VolumeInfo&)>& check, double& load_s) {
  // The library's input strategy, with a progress bar per stage and a line on how the input came in.
  std::string shown;
  std::unique_ptr<Spinner> spinner;
  std::unique_ptr<ProgressBar> bar;
  OpenEvents ev;
  ev.check = check;
  ev.loaded = [&](const LoadInfo& info) { print_warnings(in, info); };
  ev.progress = [&](const std::string& stage, double f) {
    if (stage != shown) {
      if (bar) bar->done();
      bar.reset();
      spinner.reset();
      shown = stage;
    }
    // Reading shows the time elapsed until the reader reports its first slices, then a bar of them.
    const std::string label = stage == "reading" ? "loading " + in.inputs.front() : stage;
    if (f == 0 && stage == "reading" && !bar && !spinner) spinner = std::make_unique<Spinner>(label);
    if (f > 0 && !bar) {
      spinner.reset();
      bar = std::make_unique<ProgressBar>(label);
    }
    if (bar) bar->update(f);
    if (f >= 1 && bar) bar->done();
  };
  ev.out_of_core = [&](const MemoryError& why, const std::string& dir) {
    spinner.reset();
    bar.reset();
    std::cerr << "mipcast: " << error_message(why) << ": rendering out of core, from a brick file in " << dir << "\n";
  };
  OpenedRenderer opened = open_renderer(in.inputs, in.to_load_options(), o, ev);
  spinner.reset();
  if (bar) bar->done();
  const Renderer& r = *opened.renderer;
  load_s = opened.read_seconds;
  const auto& d = r.info().dims;
  const std::string dims = std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]);
  std::ostringstream engine;
  engine << std::fixed << std::setprecision(2) << "engine " << level_name(o.level) << ", " << r.threads()
         << " thread(s), SIMD " << r.simd_target();
  auto& say = chatter() << std::fixed << std::setprecision(2);
  switch (opened.from) {
    case OpenedFrom::BrickFile:
    case OpenedFrom::OutOfCore:
      say << "mapped " << in.inputs.front() << (opened.from == OpenedFrom::OutOfCore ? " out of core" : "") << " ("
          << dims << ", " << r.schedule().block << "^3 blocks) in " << load_s << " s\n";
      break;
    case OpenedFrom::MappedRaw:
      say << "mapped " << in.inputs.front() << " (" << dims << ") in " << load_s << " s and bricked it into "
          << r.schedule().block << "^3 blocks in " << r.bricking_seconds() << " s; " << engine.str() << "\n";
      break;
    case OpenedFrom::Layers:
      say << "loaded " << in.inputs.front() << " (" << dims << ") in " << opened.layers
          << " layers and bricked it into " << r.schedule().block << "^3 blocks in " << load_s + r.bricking_seconds()
          << " s (" << load_s << " s reading, " << r.bricking_seconds() << " s bricking); " << engine.str() << "\n";
      break;
    case OpenedFrom::Whole:
      say << "loaded " << in.inputs.front() << " (" << dims << ") in " << load_s << " s";
      if (r.schedule().bricked)
        say << "; bricked into " << r.schedule().block << "^3 blocks in " << r.bricking_seconds() * 1e3 << " ms; "
            << engine.str();
      say << "\n";
      break;
  }
  return std::move(opened.renderer);
}

Loaded load(const InputOptions& in) { return load(in, in.to_load_options()); }

Loaded load(const InputOptions& in, const LoadOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  Loaded l;
  {
    // Elapsed time until the reader reports its first slices (headers, a series scan), then a bar of them.
    const std::string label = "loading " + in.inputs.front();
    auto spinner = std::make_unique<Spinner>(label);
    ProgressBar bar(label);
    LoadOptions with_bar = opt;
    with_bar.progress = [&](double f) {
      spinner.reset();
      bar.update(f);
    };
    l = load_volume(in.inputs, with_bar);
    spinner.reset();
    bar.done();
  }
  print_warnings(in, l.info);
  const auto& d = l.volume.dims;
  chatter() << "loaded " << (opt.part ? "a part of " : "") << in.inputs.front() << " (" << d[0] << "x" << d[1] << "x"
            << d[2]
            << (opt.part ? " voxels at " + std::to_string(l.place.origin[0]) + "," + std::to_string(l.place.origin[1]) +
                               "," + std::to_string(l.place.origin[2])
                         : std::string())
            << ") in " << std::fixed << std::setprecision(2) << seconds_since(t0) << " s\n";
  return l;
}

void check_output_dir(const std::string& path) {
  fs::path dir = fs::path(path).parent_path();
  if (dir.empty()) dir = ".";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(path + ": output directory " + dir.string() + " does not exist");
}

Window display_window(const RenderOptions& r, const Image& img, const VolumeInfo& vol, bool say) {
  if (!r.preset.empty()) return window_preset(r.preset);
  Window w;
  if (!r.window.empty()) {
    parse_window(r.window, w.center, w.width);
  } else {
    w = default_window(img, view_mode(r), RawRange{vol.min_raw, vol.max_raw});
    std::ostringstream o;
    o << "default window " << w.center << "," << w.width << " (center,width for --window)\n";
    if (say) chatter() << o.str();
  }
  return w;
}

void warn_preset(const RenderOptions& r, const std::string& input, const VolumeInfo& vol) {
  const double lo = vol.min_physical(), hi = vol.max_physical();
  if (!r.preset.empty() && !looks_like_hu(lo))
    std::cerr << "mipcast: warning: " << input << ": window preset '" << r.preset << "' is in HU, but the values ("
              << lo << " .. " << hi << ") do not look like a CT's\n";
}

}  // namespace mipcast::cli
