#include "open.hpp"

#include <unistd.h>

#include <array>
#include <chrono>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "mipcast/brickfile.hpp"
#include "mipcast/error.hpp"
#include "progress.hpp"

namespace fs = std::filesystem;

namespace mipcast::cli {

/// `o` with a progress bar for bricking (the renderer keeps the callback, so the bar lives as long as it).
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

bool brick_input(const InputOptions& in) {
  if (in.inputs.size() != 1) return false;
  const fs::path p(in.inputs.front());
  std::error_code ec;
  return p.extension() == ".mipc" || (fs::is_regular_file(p, ec) && is_brick_file(p.string()));
}

std::unique_ptr<Renderer> open_renderer(const InputOptions& in, const RendererOptions& o,
                                        const std::function<void(const VolumeInfo&)>& check, double& load_s) {
  const auto t0 = std::chrono::steady_clock::now();
  const Schedule schedule = resolve_schedule(o);
  auto mapped = [&](const std::string& path, const std::string& label) {
    // Mapped, not loaded: the time to first image is the checksum pass over the file and one render.
    auto r = std::make_unique<Renderer>(Renderer::open_bricks(path, with_bricking_progress(o, "checking")));
    load_s = seconds_since(t0);
    const auto& d = r->info().dims;
    chatter() << "mapped " << label << " (" << d[0] << "x" << d[1] << "x" << d[2] << ", " << r->schedule().block
              << "^3 blocks) in " << std::fixed << std::setprecision(2) << load_s << " s\n";
    check(r->info());
    return r;
  };
  // Out of core (docs/brickfile.md): bricked layer by layer into a temporary brick file, which is mapped and
  // removed at once (its pages stay mapped until the renderer goes).
  auto out_of_core = [&](const MemoryError& e) {
    if (brick_input(in) || !schedule.bricked) throw e;
    const fs::path tmp = fs::temp_directory_path() / ("mipcast-" + std::to_string(::getpid()) + ".mipc");
    const std::string why = error_message(e);
    std::unique_ptr<Renderer> r;
    std::unique_ptr<ProgressBar> bar;
    try {
      brick_input_to_file(
          in.inputs, in.to_load_options(), schedule.block, tmp.string(), "source: " + in.inputs.front(),
          [&](double f) {
            if (!bar) {  // the first layer is in: out of core works
              std::cerr << "mipcast: " << why << ": rendering out of core, from a brick file in "
                        << tmp.parent_path().string() << "\n";
              bar = std::make_unique<ProgressBar>("bricking out of core");
            }
            bar->update(f);
          },
          [&](const std::string& written) {
            bar.reset();
            r = mapped(written, in.inputs.front() + " out of core");
          });
    } catch (const MemoryError& again) {
      throw MemoryError(why + "; out of core, " + error_message(again));
    }
    return r;
  };
  if (brick_input(in) && schedule.bricked) return mapped(in.inputs.front(), in.inputs.front());
  const LoadOptions lo = in.to_load_options();
  // A raw file of 8-bit or little-endian 16-bit voxels is mapped and bricked straight from the file's pages.
  if (schedule.bricked) {
    if (std::unique_ptr<MappedInput> m = map_input(in.inputs, lo)) {
      print_warnings(in, m->info);
      VolumeInfo whole;
      whole.dims = m->buffer.dims;
      whole.spacing = m->buffer.spacing;
      check(whole);
      const double map_s = seconds_since(t0);
      try {
        bool given = false;
        auto r = std::make_unique<Renderer>(Renderer::from_parts(
            [&](BufferPart& part) {
              if (given) return false;
              given = true;
              part.buffer = m->buffer;
              part.file_mapping = true;
              return true;
            },
            with_bricking_progress(o, "bricking")));
        load_s = seconds_since(t0) - r->bricking_seconds();
        const auto& d = whole.dims;
        chatter() << "mapped " << in.inputs.front() << " (" << d[0] << "x" << d[1] << "x" << d[2] << ") in "
                  << std::fixed << std::setprecision(2) << map_s << " s and bricked it into " << schedule.block
                  << "^3 blocks in " << r->bricking_seconds() << " s; engine " << level_name(o.level) << ", "
                  << r->threads() << " thread(s), SIMD " << r->simd_target() << "\n";
        return r;
      } catch (const MemoryError& e) {
        m.reset();
        return out_of_core(e);
      }
    }
  }
  // Inputs that load in parts (not DICOM series, whose headers each part would read again) go layer by layer
  // straight into the bricks, so the whole volume is never in memory beside them. When the first layer cannot load
  // alone (e.g. floating-point data), they load whole.
  std::error_code ec;
  if (schedule.bricked && loads_in_parts(in.inputs, lo) && !fs::is_directory(in.inputs.front(), ec)) {
    LayerLoader layers(in.inputs, lo, schedule.block);
    auto spinner = std::make_unique<Spinner>("loading " + in.inputs.front());
    bool first = true, first_failed = false;
    std::array<int64_t, 3> dims{};
    auto next = [&](Volume& part, PartPlace& place) {
      Loaded l;
      if (first) {
        try {
          layers.next(l);
        } catch (const MemoryError&) {
          throw;
        } catch (const Error&) {
          first_failed = true;
          throw;
        }
        first = false;
        spinner.reset();
        print_warnings(in, l.info);
        dims = l.place.whole_dims;
        VolumeInfo whole = volume_info(l.volume);
        whole.dims = dims;
        check(whole);
      } else if (!layers.next(l)) {
        return false;
      }
      part = std::move(l.volume);
      place = l.place;
      return true;
    };
    try {
      auto r =
          std::make_unique<Renderer>(Renderer::from_parts(next, with_bricking_progress(o, "loading and bricking")));
      const double total = seconds_since(t0);
      load_s = total - r->bricking_seconds();
      chatter() << "loaded " << in.inputs.front() << " (" << dims[0] << "x" << dims[1] << "x" << dims[2] << ") in "
                << layers.layers() << " layers and bricked it into " << schedule.block << "^3 blocks in " << std::fixed
                << std::setprecision(2) << total << " s (" << load_s << " s reading, " << r->bricking_seconds()
                << " s bricking); engine " << level_name(o.level) << ", " << r->threads() << " thread(s), SIMD "
                << r->simd_target() << "\n";
      return r;
    } catch (const MemoryError& e) {
      return out_of_core(e);
    } catch (const Error&) {
      if (!first_failed) throw;
    }
  }
  try {
    Loaded l = load(in);
    load_s = seconds_since(t0);
    check(volume_info(l.volume));
    return make_renderer(std::move(l.volume), o);
  } catch (const MemoryError& e) {
    return out_of_core(e);
  }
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
    w = default_window(img, parse_mode(r.mode), RawRange{vol.min_raw, vol.max_raw});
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
