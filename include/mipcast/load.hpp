#pragma once
// Reading volumes (DICOM series, NIfTI, NRRD, MetaImage, raw, built-in phantom) into the canonical LPS frame.
#include <array>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mipcast/convert.hpp"
#include "mipcast/error.hpp"
#include "mipcast/export.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// Chooses the part to load: called once the reader knows the whole volume's canonical dims and the canonical axis
/// along which the file stores its slices (file axis 2); returns the first and last canonical plane (inclusive)
/// along that axis, at least 2 planes. It runs where the reader runs (in the child process of an isolated reader).
using PartChooser = std::function<std::array<int64_t, 2>(const std::array<int64_t, 3>& whole_dims, int axis)>;

struct LoadOptions {
  std::optional<std::array<int64_t, 3>> raw_dims;  // raw files: X,Y,Z
  std::string raw_type;                            // raw files: u16be, i16le, f32le, ...
  std::optional<std::array<double, 3>> spacing;    // mm: required for raw, overrides the file's otherwise
  std::string series_uid;                          // a DICOM directory's series (default: the one with most slices)
  /// Parse DICOM, NIfTI, NRRD and MetaImage files with their third-party parsers in a child process, so that a parser
  /// abort or memory fault on a hostile file becomes an Error (the fuzzers switch it off to see the parsers'
  /// coverage). What mipcast's own code reads (series of native DICOM slices, uncompressed voxels) is read here.
  bool isolate = true;
  size_t memory_limit = 0;  // most bytes of the loaded volume; 0: the machine's available memory
  /// Empty: the whole volume. Else only the chosen planes are read (phantom, raw, DICOM series, NIfTI and
  /// uncompressed MetaImage; NRRD, compressed MetaImage and single DICOM files are read whole, then cropped), with
  /// the values the whole load gives there. That needs integer data that fits 16 bits (a mapping from the data's
  /// range would differ between parts); a part of a signed type is always int16.
  PartChooser part;
  /// Called with the fraction (0..1) of the volume's slices read so far, as the voxels are read, one call at a time
  /// (from the loading thread or one of the reader's threads; for an isolated reader from the loading thread, as
  /// the child reports). Empty: no reports.
  std::function<void(double)> progress;
};

struct Loaded {
  Volume volume;
  LoadInfo info;
  PartPlace place;  // whole_dims == volume.dims and origin 0 for a whole volume
};

/// Whether load_volume reads a part of `inputs` without reading the rest (phantom, raw, a DICOM series, NIfTI).
bool loads_in_parts(const std::vector<std::string>& inputs, const LoadOptions& opt);

/// Loads `inputs` one layer of blocks of edge `block` at a time (planes layer * block .. (layer + 1) * block, the
/// last to the end), along the axis the file stores its slices on, for inputs that load in parts.
class LayerLoader {
 public:
  LayerLoader(std::vector<std::string> inputs, LoadOptions opt, int block);
  /// Loads the next layer into `out` and returns true, or returns false once all are loaded. Throws Error as
  /// load_volume does.
  bool next(Loaded& out);
  /// The number of layers (1 before the first is loaded).
  int64_t layers() const { return layers_; }

 private:
  std::vector<std::string> inputs_;
  LoadOptions opt_;
  int block_;
  int64_t layer_ = 0, layers_ = 1;
};

class MappingWatch;

/// An input's voxels mapped read-only from its file, to brick straight from (Renderer::from_parts); unmapped when
/// destroyed. The mapping is watched: bricking from it throws Error naming the file when the file is truncated or
/// rewritten meanwhile (docs/robustness.md, "Files that change while mapped").
class MappedInput {
 public:
  MappedInput(void* base, size_t length);
  ~MappedInput();
  MappedInput(const MappedInput&) = delete;
  MappedInput& operator=(const MappedInput&) = delete;
  VolumeBuffer buffer;  // the voxels in the canonical frame (the whole volume)
  LoadInfo info;

 private:
  friend std::unique_ptr<MappedInput> map_input(const std::vector<std::string>&, const LoadOptions&);
  void* base_;
  size_t length_;
  std::unique_ptr<MappingWatch> watch_;
};
/// A single raw file of 8-bit or little-endian 16-bit voxels, checked as load_volume checks it and mapped instead
/// of read (no copy of the file into memory); nullptr for every other input (those are read).
std::unique_ptr<MappedInput> map_input(const std::vector<std::string>& inputs, const LoadOptions& opt);

/// What brick_input_to_file made.
struct BrickedInput {
  VolumeInfo volume;      // the whole volume (its raw range included)
  LoadInfo load;          // as the reader described the input
  bool streamed = false;  // bricked layer by layer (false: loaded whole first)
  double seconds = 0;
};
/// Called with the temporary file's path before it is removed (to map it): the file is then not committed.
using WrittenBricks = std::function<void(const std::string& temporary_path)>;
/// Bricks `inputs` into a brick file at `path` (docs/brickfile.md) with edge `block`. Inputs whose readers load a
/// part alone (phantom, raw, DICOM series, NIfTI) go one layer of blocks at a time, so memory stays near one
/// layer's voxels; others (and signed data without negative values) are loaded whole first. `progress` gets the
/// fraction done. The file is written beside `path` and renamed over it when complete, or with `written`, given
/// to `written` and then removed. Throws Error naming the input or the output.
BrickedInput brick_input_to_file(const std::vector<std::string>& inputs, const LoadOptions& opt, int block,
                                 const std::string& path, const std::string& description,
                                 const std::function<void(double)>& progress = {}, const WrittenBricks& written = {});

/// How open_renderer brought an input to its renderer.
enum class OpenedFrom {
  BrickFile,  // a brick file, mapped after its checksums
  MappedRaw,  // a raw file's pages, bricked straight from the mapping
  Layers,     // loaded one layer of blocks at a time into the bricks
  Whole,      // loaded whole, then bricked (the reference level keeps it)
  OutOfCore,  // the bricks did not fit the memory limit: bricked into a temporary brick file, which is mapped
};
const char* opened_from_name(OpenedFrom f);  // "brick file", "mapped raw file", "layers", "whole load", "out of core"
/// Whether `inputs` is one brick file (.mipc, or a file with the brick file signature).
bool is_brick_input(const std::vector<std::string>& inputs);

/// What open_renderer tells while it works; each is optional and called on the opening thread.
struct OpenEvents {
  /// The whole volume's description before it is bricked (its raw range only once bricked); throw to refuse it.
  std::function<void(const VolumeInfo&)> check;
  /// The reader's description of the input (its warnings), once read.
  std::function<void(const LoadInfo&)> loaded;
  /// Progress of a stage, fraction 0..1: "reading", "checking" (a brick file's checksums), "bricking", "loading and
  /// bricking" (layers), "bricking out of core".
  std::function<void(const std::string& stage, double fraction)> progress;
  /// The input goes out of core, because of `why`, through a temporary brick file in `directory`.
  std::function<void(const MemoryError& why, const std::string& directory)> out_of_core;
};

struct OpenedRenderer {
  std::unique_ptr<Renderer> renderer;
  OpenedFrom from = OpenedFrom::Whole;
  double read_seconds = 0;  // until bricking (or mapping) started
  int64_t layers = 1;       // OpenedFrom::Layers: the layers read
};

/// The renderer of `inputs` (docs/api.md, "Opening an input"), by the way that needs the least memory and time: a
/// brick file is mapped; a raw file of 8-bit or little-endian 16-bit voxels is bricked from its mapped pages; inputs
/// that load in parts go layer by layer into the bricks; others load whole. When the bricks do not fit the memory
/// limit (opt.memory_limit), the input is bricked into a temporary brick file in $TMPDIR and rendered from its
/// mapping, with about half the limit resident. The reference level loads whole. Throws Error naming the input.
OpenedRenderer open_renderer(const std::vector<std::string>& inputs, const LoadOptions& load,
                             const RendererOptions& opt, const OpenEvents& events = {});

/// Reads `inputs` (one path or phantom name, or several per-slice raw files) into the canonical frame.
/// Throws Error with a one-line message naming the file and the problem.
Loaded load_volume(const std::vector<std::string>& inputs, const LoadOptions& opt);

MIPCAST_API_END
}  // namespace mipcast
