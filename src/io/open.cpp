// The input strategy (docs/api.md, "Opening an input"): which way an input reaches the bricks.
#include <unistd.h>

#include <chrono>
#include <filesystem>

#include "mipcast/brickfile.hpp"
#include "mipcast/error.hpp"
#include "mipcast/load.hpp"

namespace fs = std::filesystem;

namespace mipcast {

const char* opened_from_name(OpenedFrom f) {
  switch (f) {
    case OpenedFrom::BrickFile:
      return "brick file";
    case OpenedFrom::MappedRaw:
      return "mapped raw file";
    case OpenedFrom::Layers:
      return "layers";
    case OpenedFrom::Whole:
      return "whole load";
    case OpenedFrom::OutOfCore:
      return "out of core";
  }
  return "?";
}

bool is_brick_input(const std::vector<std::string>& inputs) {
  if (inputs.size() != 1) return false;
  const fs::path p(inputs.front());
  std::error_code ec;
  return p.extension() == ".mipc" || (fs::is_regular_file(p, ec) && is_brick_file(p.string()));
}

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

class Opener {
 public:
  Opener(const std::vector<std::string>& inputs, const LoadOptions& load, const RendererOptions& opt,
         const OpenEvents& events)
      : inputs_(inputs), load_(load), opt_(opt), ev_(events), schedule_(resolve_schedule(opt)) {}

  OpenedRenderer open() {
    if (is_brick_input(inputs_) && schedule_.bricked) return mapped(inputs_.front(), OpenedFrom::BrickFile);
    if (schedule_.bricked)
      if (std::unique_ptr<MappedInput> m = map_input(inputs_, load_)) return from_mapping(std::move(m));
    // Inputs that load in parts (not DICOM series, whose headers each part would read again) go layer by layer
    // straight into the bricks, so the whole volume is never in memory beside them. When the first layer cannot
    // load alone (e.g. floating-point data), they load whole.
    std::error_code ec;
    if (schedule_.bricked && loads_in_parts(inputs_, load_) && !fs::is_directory(inputs_.front(), ec)) {
      OpenedRenderer r;
      if (by_layers(r)) return r;
    }
    try {
      LoadOptions lo = load_;
      lo.progress = stage("reading");
      if (ev_.progress) ev_.progress("reading", 0);  // until the reader reports its first slices
      Loaded l = load_volume(inputs_, lo);
      if (ev_.loaded) ev_.loaded(l.info);
      OpenedRenderer r;
      r.from = OpenedFrom::Whole;
      r.read_seconds = seconds_since(t0_);
      if (ev_.check) ev_.check(volume_info(l.volume));
      r.renderer = std::make_unique<Renderer>(std::move(l.volume), with_progress("bricking"));
      return r;
    } catch (const MemoryError& e) {
      return out_of_core(e);
    }
  }

 private:
  const std::vector<std::string>& inputs_;
  const LoadOptions& load_;
  const RendererOptions& opt_;
  const OpenEvents& ev_;
  const Schedule schedule_;
  const std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();

  std::function<void(double)> stage(const std::string& name) const {
    if (!ev_.progress) return {};
    return [this, name](double f) { ev_.progress(name, f); };
  }
  RendererOptions with_progress(const std::string& name) const {
    RendererOptions o = opt_;
    o.progress = [this, name](double f) {
      if (opt_.progress) opt_.progress(f);
      if (ev_.progress) ev_.progress(name, f);
    };
    return o;
  }

  // Mapped, not loaded: the time to first image is the checksum pass over the file and one render.
  OpenedRenderer mapped(const std::string& path, OpenedFrom from) {
    OpenedRenderer r;
    r.from = from;
    r.renderer = std::make_unique<Renderer>(Renderer::open_bricks(path, with_progress("checking")));
    r.read_seconds = seconds_since(t0_);
    if (ev_.check) ev_.check(r.renderer->info());
    return r;
  }

  // A raw file of 8-bit or little-endian 16-bit voxels, bricked straight from the file's pages.
  OpenedRenderer from_mapping(std::unique_ptr<MappedInput> m) {
    if (ev_.loaded) ev_.loaded(m->info);
    VolumeInfo whole;
    whole.dims = m->buffer.dims;
    whole.spacing = m->buffer.spacing;
    if (ev_.check) ev_.check(whole);
    OpenedRenderer r;
    r.from = OpenedFrom::MappedRaw;
    r.read_seconds = seconds_since(t0_);
    try {
      bool given = false;
      r.renderer = std::make_unique<Renderer>(Renderer::from_parts(
          [&](BufferPart& part) {
            if (given) return false;
            given = true;
            part.buffer = m->buffer;
            part.file_mapping = true;
            return true;
          },
          with_progress("bricking")));
      return r;
    } catch (const MemoryError& e) {
      m.reset();
      return out_of_core(e);
    }
  }

  // False when the first layer cannot load alone.
  bool by_layers(OpenedRenderer& r) {
    LayerLoader layers(inputs_, load_, schedule_.block);
    bool first = true, first_failed = false;
    auto next = [&](Volume& part, PartPlace& place) {
      Loaded l;
      if (first) {
        if (ev_.progress) ev_.progress("reading", 0);
        try {
          layers.next(l);
        } catch (const MemoryError&) {
          throw;
        } catch (const Error&) {
          first_failed = true;
          throw;
        }
        first = false;
        if (ev_.loaded) ev_.loaded(l.info);
        VolumeInfo whole = volume_info(l.volume);
        whole.dims = l.place.whole_dims;
        if (ev_.check) ev_.check(whole);
      } else if (!layers.next(l)) {
        return false;
      }
      part = std::move(l.volume);
      place = l.place;
      return true;
    };
    try {
      r.renderer = std::make_unique<Renderer>(Renderer::from_parts(next, with_progress("loading and bricking")));
      r.from = OpenedFrom::Layers;
      r.layers = layers.layers();
      r.read_seconds = seconds_since(t0_) - r.renderer->bricking_seconds();
      return true;
    } catch (const MemoryError& e) {
      r = out_of_core(e);
      return true;
    } catch (const Error&) {
      if (!first_failed) throw;
    }
    return false;
  }

  // Out of core (docs/brickfile.md): bricked layer by layer into a temporary brick file, which is mapped and
  // removed at once (its pages stay mapped until the renderer goes).
  OpenedRenderer out_of_core(const MemoryError& e) {
    if (is_brick_input(inputs_) || !schedule_.bricked) throw e;
    const fs::path tmp = fs::temp_directory_path() / ("mipcast-" + std::to_string(::getpid()) + ".mipc");
    OpenedRenderer r;
    bool started = false;
    try {
      brick_input_to_file(
          inputs_, load_, schedule_.block, tmp.string(), "source: " + inputs_.front(),
          [&](double f) {
            if (!started) {  // the first layer is in: out of core works
              started = true;
              if (ev_.out_of_core) ev_.out_of_core(e, tmp.parent_path().string());
            }
            if (ev_.progress) ev_.progress("bricking out of core", f);
          },
          [&](const std::string& written) { r = mapped(written, OpenedFrom::OutOfCore); });
    } catch (const MemoryError& again) {
      throw MemoryError(std::string(e.what()) + "; out of core, " + again.what());
    }
    return r;
  }
};

}  // namespace

OpenedRenderer open_renderer(const std::vector<std::string>& inputs, const LoadOptions& load,
                             const RendererOptions& opt, const OpenEvents& events) {
  if (inputs.empty()) throw Error("input", "none given");
  return Opener(inputs, load, opt, events).open();
}

}  // namespace mipcast
