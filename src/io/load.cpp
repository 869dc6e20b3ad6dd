#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "isolate.hpp"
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
  check_dims(spec, dims, 2, opt.memory_limit);
  Loaded out;
  out.volume = make_phantom(dims, opt.spacing.value_or(std::array<double, 3>{1, 1, 1}), opt.memory_limit);
  LoadInfo& info = out.info;
  info.format = "phantom";
  info.stored_type = "int16";
  info.dims_as_read = dims;
  info.spacing_as_read = out.volume.spacing;
  info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  info.slice_count = int(dims[2]);
  return out;
}

Loaded read_file(const std::vector<std::string>& inputs, const LoadOptions& opt) {
  const std::string& in = inputs.front();
  Loaded out;
  if (opt.raw_dims || !opt.raw_type.empty()) {
    out = read_raw(inputs, opt);
  } else if (inputs.size() > 1) {
    throw Error(in + ": several inputs are only accepted as raw slices (give raw dims and type)");
  } else if (fs::is_directory(in)) {
    std::error_code ec;
    if (fs::is_empty(in, ec)) throw Error(in + ": directory is empty");
    out = run_isolated(in, "DICOM", opt, [&] { return read_dicom_dir(in, opt); });
  } else if (ends_with(in, ".nii") || ends_with(in, ".nii.gz")) {
    out = run_isolated(in, "NIfTI", opt, [&] { return read_itk_file(in, "NIfTI", opt); });
  } else if (ends_with(in, ".nrrd") || ends_with(in, ".nhdr")) {
    out = run_isolated(in, "NRRD", opt, [&] { return read_itk_file(in, "NRRD", opt); });
  } else if (ends_with(in, ".mha") || ends_with(in, ".mhd")) {
    out = run_isolated(in, "MetaImage", opt, [&] { return read_itk_file(in, "MetaImage", opt); });
  } else if (ends_with(in, ".dcm")) {
    out = run_isolated(in, "DICOM", opt, [&] { return read_itk_file(in, "DICOM", opt); });
  } else {
    std::ifstream f(in, std::ios::binary);
    if (!f) throw Error(in + ": cannot open file");
    throw Error(in +
                ": unknown format (expected a DICOM directory, .nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, or raw "
                "with its dims, type and spacing)");
  }
  return out;
}

}  // namespace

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
