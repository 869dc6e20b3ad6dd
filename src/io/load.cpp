#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "isolate.hpp"
#include "mipcast/brickfile.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "readers.hpp"

namespace fs = std::filesystem;

namespace mipcast {

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  if (s.size() < suffix.size()) return false;
  return std::equal(suffix.rbegin(), suffix.rend(), s.rbegin(),
                    [](char a, char b) { return std::tolower((unsigned char)a) == b; });
}

Loaded load_phantom(const std::string& spec, const LoadOptions& opt) {
  std::array<int64_t, 3> dims;
  parse_phantom_spec(spec, dims);
  Loaded out;
  LoadInfo& info = out.info;
  const SliceRange r = choose_slices(spec, dims, 2, info, opt);  // file axes are canonical, none flipped
  out.place = r.place;
  out.volume = make_phantom(dims, opt.spacing.value_or(std::array<double, 3>{1, 1, 1}),
                            {r.first, r.first + r.dims[2] - 1}, opt.memory_limit);
  info.format = "phantom";
  info.stored_type = "int16";
  info.dims_as_read = dims;
  info.spacing_as_read = out.volume.spacing;
  info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  info.slice_count = int(dims[2]);
  return out;
}

// A brick file (docs/brickfile.md), reassembled into a volume (or the chosen part of it). Its frame is canonical.
Loaded load_brick_file(const std::string& in, const LoadOptions& opt) {
  BrickFileInfo bi;
  Loaded out;
  LoadInfo& info = out.info;
  Volume whole = read_brick_file(in, &bi);
  info.format = "mipcast brick file";
  info.stored_type = type_name(whole.type);
  info.dims_as_read = whole.dims;
  info.spacing_as_read = whole.spacing;
  info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  info.slice_count = int(whole.dims[2]);
  info.description = bi.description;
  const SliceRange r = choose_slices(in, whole.dims, 2, info, opt);
  out.place = r.place;
  if (r.dims[2] == whole.dims[2]) {
    out.volume = std::move(whole);
    return out;
  }
  Volume& v = out.volume;
  v.dims = r.dims;
  v.spacing = whole.spacing;
  v.type = whole.type;
  v.map = whole.map;
  v.allocate(in, opt.memory_limit);
  const size_t plane = size_t(v.dims[0] * v.dims[1]);
  std::copy(whole.raw.begin() + std::ptrdiff_t(size_t(r.first) * plane),
            whole.raw.begin() + std::ptrdiff_t(size_t(r.first + r.dims[2]) * plane), v.raw.begin());
  v.update_range();
  return out;
}

Loaded read_file(const std::vector<std::string>& inputs, const LoadOptions& opt) {
  const std::string& in = inputs.front();
  Loaded out;
  if (opt.raw_dims || !opt.raw_type.empty()) {
    out = read_raw(inputs, opt);
  } else if (inputs.size() > 1) {
    throw Error(in + ": several inputs are only accepted as raw slices (give raw dims and type)");
  } else if (ends_with(in, ".mipc") || (!fs::is_directory(in) && is_brick_file(in))) {
    out = load_brick_file(in, opt);
  } else if (fs::is_directory(in)) {
    std::error_code ec;
    if (fs::is_empty(in, ec)) throw Error(in + ": directory is empty");
    // Every file's header is checked first (mipcast's own code, on all cores). A series of native slices is then
    // read here, by mipcast too; any other goes through GDCM in the reader child.
    const DicomFiles headers = check_dicom_dir(in);
    if (auto native = read_native_dicom_dir(in, headers, opt))
      out = std::move(*native);
    else
      out = run_isolated(in, "DICOM", opt, [&] { return read_dicom_dir(in, headers, opt); });
  } else if (ends_with(in, ".nii") || ends_with(in, ".nii.gz")) {
    out = run_isolated(in, "NIfTI", opt, [&](VoxelPlan& plan) { return read_itk_file(in, "NIfTI", opt, &plan); });
  } else if (ends_with(in, ".nrrd") || ends_with(in, ".nhdr")) {
    out = run_isolated(in, "NRRD", opt, [&](VoxelPlan& plan) { return read_itk_file(in, "NRRD", opt, &plan); });
  } else if (ends_with(in, ".mha") || ends_with(in, ".mhd")) {
    out =
        run_isolated(in, "MetaImage", opt, [&](VoxelPlan& plan) { return read_itk_file(in, "MetaImage", opt, &plan); });
  } else if (ends_with(in, ".dcm")) {
    out = run_isolated(in, "DICOM", opt, [&] { return read_itk_file(in, "DICOM", opt); });
  } else {
    std::ifstream f(in, std::ios::binary);
    if (!f) throw Error(in + ": cannot open file");
    throw Error(in +
                ": unknown format (expected a DICOM directory, .nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .mipc, or "
                "raw with its dims, type and spacing)");
  }
  return out;
}

}  // namespace

SliceRange choose_slices(const std::string& name, const std::array<int64_t, 3>& dims, size_t bytes,
                         const LoadInfo& info, const LoadOptions& opt) {
  SliceRange r{0, dims, {}};
  for (int a = 0; a < 3; ++a) r.place.whole_dims[info.axis_to_canonical[a]] = dims[a];
  if (!opt.part) {
    check_dims(name, dims, bytes, opt.memory_limit);
    return r;
  }
  check_dims(name, dims, 0);
  const int axis = info.axis_to_canonical[2];
  const int64_t n = dims[2];
  const auto [first, last] = opt.part(r.place.whole_dims, axis);
  if (first < 0 || last >= n || last - first + 1 < 2)
    throw Error("part", "planes " + std::to_string(first) + ".." + std::to_string(last) + " along axis " +
                            std::to_string(axis) + " are not at least 2 planes within 0.." + std::to_string(n - 1));
  r.place.origin[axis] = first;
  r.first = info.flipped[2] ? n - 1 - last : first;
  r.dims[2] = last - first + 1;
  check_dims(name, r.dims, bytes, opt.memory_limit);
  return r;
}

Loaded load_volume(const std::vector<std::string>& inputs, const LoadOptions& opt) {
  if (inputs.empty()) throw Error("input: no input given");
  const std::string& in = inputs.front();
  if (opt.spacing) {
    for (double s : *opt.spacing)
      if (!(s > 0) || !std::isfinite(s) || s > 1e6) throw Error("spacing", "each value must be > 0 mm");
  }
  Loaded out;
  if (in.rfind("phantom:", 0) == 0) {
    out = load_phantom(in, opt);
  } else {
    for (const auto& f : inputs) {
      std::error_code ec;
      if (!fs::exists(f, ec)) throw Error(f + ": no such file or directory");
    }
    try {
      out = read_file(inputs, opt);
    } catch (const Error& e) {  // the shared conversion step names "volume": name the input instead
      const std::string m = e.what();
      if (m.rfind("volume: ", 0) != 0) throw;
      if (dynamic_cast<const MemoryError*>(&e)) throw MemoryError(in + ": " + m.substr(8));
      throw Error(in + ": " + m.substr(8));
    }
    if (opt.spacing && out.info.format != "raw") {
      for (int a = 0; a < 3; ++a) out.volume.spacing[out.info.axis_to_canonical[a]] = (*opt.spacing)[a];
      out.info.warnings.push_back("spacing overridden by the given spacing");
    }
  }
  return out;
}

}  // namespace mipcast
