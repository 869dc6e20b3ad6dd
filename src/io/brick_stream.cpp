// Bricking an input into a brick file band by band (docs/brickfile.md): one layer of blocks along the axis the
// file stores its slices on is loaded, bricked and written at a time, so the whole volume is never in memory.
#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <optional>

#include "mipcast/brickfile.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "readers.hpp"

namespace fs = std::filesystem;

namespace mipcast {

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// The caller's description, then what the reader said of the input.
std::string describe(const std::string& description, const LoadInfo& info) {
  std::string d = description;
  auto line = [&](const std::string& s) { d += (d.empty() ? "" : "\n") + s; };
  line("format: " + info.format);
  if (!info.series_uid.empty()) line("series: " + info.series_uid);
  if (!info.description.empty()) line(info.description);
  for (const auto& w : info.warnings) line("warning: " + w);
  return d;
}

}  // namespace

bool loads_in_parts(const std::vector<std::string>& inputs, const LoadOptions& opt) {
  const std::string& in = inputs.front();
  std::error_code ec;
  return in.rfind("phantom:", 0) == 0 || opt.raw_dims || !opt.raw_type.empty() ||
         (inputs.size() == 1 && fs::is_directory(in, ec)) || ends_with(in, ".nii");
}

LayerLoader::LayerLoader(std::vector<std::string> inputs, LoadOptions opt, int block)
    : inputs_(std::move(inputs)), opt_(std::move(opt)), block_(block) {
  check_block_edge(block);
}

bool LayerLoader::next(Loaded& out) {
  if (layer_ == layers_) return false;
  LoadOptions part = opt_;
  const int64_t layer = layer_;
  const int B = block_;
  // The planes of block layer `layer` along an axis of n planes (its boundary planes included).
  part.part = [layer, B](const std::array<int64_t, 3>& whole, int a) -> std::array<int64_t, 2> {
    const int64_t n = whole[a];
    return {layer * B, layer + 1 == block_layers(n, B) ? n - 1 : (layer + 1) * B};
  };
  out = load_volume(inputs_, part);
  if (layer_ == 0) {
    const auto& whole = out.place.whole_dims;
    int axis = 2;
    for (int a = 0; a < 3; ++a)
      if (out.volume.dims[a] != whole[a] || out.place.origin[a] != 0) axis = a;
    // A single layer: the part is the whole, along whichever axis the reader chose.
    if (out.volume.dims == whole) axis = 2;
    layers_ = block_layers(whole[axis], B);
  }
  ++layer_;
  return true;
}

namespace {

BrickedInput brick_to_file(const std::vector<std::string>& inputs, const LoadOptions& opt, int block,
                           const std::string& path, const std::string& description,
                           const std::function<void(double)>& progress, const WrittenBricks& written);

}  // namespace

BrickedInput brick_input_to_file(const std::vector<std::string>& inputs, const LoadOptions& opt, int block,
                                 const std::string& path, const std::string& description,
                                 const std::function<void(double)>& progress, const WrittenBricks& written) {
  check_block_edge(block);
  // Compressed voxels are decompressed once into an uncompressed twin beside the brick file, which then loads layer
  // by layer as the uncompressed file would; errors name the input, not the twin.
  const std::string& in = inputs.front();
  std::unique_ptr<Twin> twin;
  std::error_code ec;
  if (inputs.size() == 1 && !opt.raw_dims && opt.raw_type.empty() && fs::is_regular_file(in, ec))
    twin = decompressed_twin(in, fs::absolute(path).parent_path().string());
  if (!twin) return brick_to_file(inputs, opt, block, path, description, progress, written);
  try {
    return brick_to_file({twin->path()}, opt, block, path, description, progress, written);
  } catch (const Error& e) {
    std::string m = e.what();
    for (const std::string& t : {twin->path(), twin->data->path()})
      for (size_t at = m.find(t); at != std::string::npos; at = m.find(t, at + in.size())) m.replace(at, t.size(), in);
    if (dynamic_cast<const MemoryError*>(&e)) throw MemoryError(m);
    throw Error(m);
  }
}

namespace {

BrickedInput brick_to_file(const std::vector<std::string>& inputs, const LoadOptions& opt, int block,
                           const std::string& path, const std::string& description,
                           const std::function<void(double)>& progress, const WrittenBricks& written) {
  const auto t0 = std::chrono::steady_clock::now();
  BrickedInput result;
  auto say = [&](double f) {
    if (progress) progress(std::clamp(f, 0.0, 1.0));
  };
  std::unique_ptr<BrickFileBuilder> writer;
  bool signed_parts = false;
  auto whole = [&](double from) {  // progress from `from` to 1
    writer.reset();
    result = BrickedInput();
    Loaded l = load_volume(inputs, opt);
    result.load = l.info;
    result.volume = volume_info(l.volume);
    writer = std::make_unique<BrickFileBuilder>(path, result.volume, block, describe(description, l.info));
    writer->add(std::move(l.volume), {}, [&](double f) { say(from + (1 - from) * 0.5 * f); });
    writer->finish(!written, [&](double f) { say(from + (1 - from) * (0.5 + 0.5 * f)); });
  };
  // Uncompressed NRRD and MetaImage files also load in parts, their voxels read by mipcast (whole loads in memory
  // read them in one go). When the first layer cannot load alone (values mapped from the whole volume's range:
  // floats, scaled integers), the volume loads whole.
  std::optional<LayerLoader> layers;
  Loaded first;
  bool more = false;
  if (loads_in_parts(inputs, opt) || (inputs.size() == 1 && uncompressed_voxels(inputs.front()))) {
    layers.emplace(inputs, opt, block);
    try {
      more = layers->next(first);
    } catch (const MemoryError&) {
      throw;
    } catch (const Error&) {
      layers.reset();
    }
  }
  if (!layers) {
    whole(0);
  } else {
    result.streamed = true;
    int64_t done = 0;
    for (Loaded l = std::move(first); more; more = layers->next(l)) {
      if (!writer) {
        result.load = l.info;
        result.volume = volume_info(l.volume);
        result.volume.dims = l.place.whole_dims;
        signed_parts = l.volume.type == ValueType::I16;
        writer = std::make_unique<BrickFileBuilder>(path, result.volume, block, describe(description, l.info),
                                                    opt.memory_limit);
      }
      writer->add(std::move(l.volume), l.place);
      say(0.9 * double(++done) / double(layers->layers()));
    }
    if (signed_parts && storage_type(int32_t(writer->min_raw()) - 32768) == ValueType::U16) {
      // Signed data without a negative value: the storage rule stores it as uint16, which parts (int16) cannot know
      // until the end. Loaded whole instead.
      whole(0.9);
    } else {
      writer->finish(!written, [&](double f) { say(0.9 + 0.1 * f); });
    }
  }
  result.volume.min_raw = writer->min_raw();
  result.volume.max_raw = writer->max_raw();
  if (written) written(writer->temporary_path());
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

}  // namespace

}  // namespace mipcast
