#include "fuzz/fuzz_input.hpp"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <optional>

#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "src/cli/cli.hpp"
#include "src/cli/commands.hpp"
#include "src/cli/serve.hpp"
#include "src/io/readers.hpp"
#include "src/render/engine.hpp"

namespace fs = std::filesystem;

namespace mipcast::fuzz {

namespace {

std::vector<std::string> split_parts(const std::string& s) {
  std::vector<std::string> parts;
  const std::string marker = kPartMarker;
  size_t start = 0;
  for (;;) {
    const size_t at = s.find(marker, start);
    if (at == std::string::npos) break;
    parts.push_back(s.substr(start, at - start));
    start = at + marker.size();
  }
  parts.push_back(s.substr(start));
  return parts;
}

// "<prefix><i><suffix>" (built with append: g++ 12 warns falsely on operator+ chains here).
std::string numbered(const char* prefix, size_t i, const char* suffix) {
  return std::string(prefix).append(std::to_string(i)).append(suffix);
}

void write(const fs::path& p, const std::string& bytes) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), std::streamsize(bytes.size()));
}

}  // namespace

const char* kind_name(Kind k) {
  switch (k) {
    case Kind::Dicom:
      return "dicom";
    case Kind::DicomSeries:
      return "dicom_series";
    case Kind::DicomNative:
      return "dicom_native";
    case Kind::Nifti:
      return "nifti";
    case Kind::Nrrd:
      return "nrrd";
    case Kind::MetaImage:
      return "metaimage";
    case Kind::Raw:
      return "raw";
    case Kind::Brick:
      return "brick";
    case Kind::Cli:
      return "cli";
    case Kind::Request:
      return "request";
    case Kind::Tf:
      return "tf";
  }
  return "?";
}

std::vector<Kind> all_kinds() {
  return {Kind::Dicom, Kind::DicomSeries, Kind::DicomNative, Kind::Nifti,   Kind::Nrrd, Kind::MetaImage,
          Kind::Raw,   Kind::Brick,       Kind::Cli,         Kind::Request, Kind::Tf};
}

Kind parse_kind(const std::string& name) {
  for (Kind k : all_kinds())
    if (name == kind_name(k)) return k;
  throw Error("fuzz: unknown target '" + name + "'");
}

std::string join_parts(const std::vector<std::string>& parts) {
  std::string s;
  for (size_t i = 0; i < parts.size(); ++i) s += (i ? kPartMarker : "") + parts[i];
  return s;
}

std::string join_args(const std::vector<std::string>& args) {
  std::string s;
  for (size_t i = 0; i < args.size(); ++i) {
    if (i) s.push_back('\0');
    s += args[i];
  }
  return s;
}

const std::vector<std::string>& raw_type_names() {
  static const std::vector<std::string> names = {"u8",    "i8",    "u16le", "u16be", "i16le", "i16be", "u32le", "u32be",
                                                 "i32le", "i32be", "f32le", "f32be", "f64le", "f64be", "u16",   "x9"};
  return names;
}

Settings& settings() {
  static Settings s;
  return s;
}

Case unpack(Kind k, const uint8_t* data, size_t size, const fs::path& dir) {
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir);
  const std::string all(reinterpret_cast<const char*>(data), size);
  const uint8_t b0 = size ? data[0] : 0;
  const std::string rest = size ? all.substr(1) : "";
  Case c;
  c.options.memory_limit = settings().memory_limit;
  c.options.isolate = settings().isolate;
  switch (k) {
    case Kind::Dicom:
      write(dir / "in.dcm", all);
      c.inputs = {(dir / "in.dcm").string()};
      break;
    case Kind::DicomSeries:
    case Kind::DicomNative: {
      const fs::path series = dir / "series";
      fs::create_directories(series);
      const auto parts = split_parts(all);
      for (size_t i = 0; i < parts.size() && i < 16; ++i) write(series / numbered("s", i, ".dcm"), parts[i]);
      c.inputs = {series.string()};
      break;
    }
    case Kind::Nifti: {
      const fs::path p = dir / ((b0 & 1) ? "in.nii.gz" : "in.nii");
      write(p, rest);
      c.inputs = {p.string()};
      break;
    }
    case Kind::Nrrd:
    case Kind::MetaImage: {
      const bool nrrd = k == Kind::Nrrd;
      if (!(b0 & 1)) {
        const fs::path p = dir / (nrrd ? "in.nrrd" : "in.mha");
        write(p, rest);
        c.inputs = {p.string()};
      } else {
        const auto parts = split_parts(rest);
        const char* names[3] = {nrrd ? "in.nhdr" : "in.mhd", "in.raw", nrrd ? "in.raw.gz" : "in.zraw"};
        for (size_t i = 0; i < parts.size() && i < 3; ++i) write(dir / names[i], parts[i]);
        c.inputs = {(dir / names[0]).string()};
      }
      break;
    }
    case Kind::Raw: {
      uint8_t h[8] = {0};
      std::memcpy(h, data, std::min<size_t>(size, 8));
      c.options.raw_dims = std::array<int64_t, 3>{h[0] | (h[1] << 8), h[2] | (h[3] << 8), h[4] | (h[5] << 8)};
      c.options.raw_type = raw_type_names()[h[6] % raw_type_names().size()];
      if (!(h[7] & 2)) c.options.spacing = std::array<double, 3>{1, 1, 1};
      const std::string payload = size > 8 ? all.substr(8) : "";
      if (h[7] & 1) {
        const fs::path slices = dir / "slices";
        fs::create_directories(slices);
        const auto parts = split_parts(payload);
        for (size_t i = 0; i < parts.size() && i < 64; ++i) write(slices / numbered("z", i, ""), parts[i]);
        c.inputs = {slices.string()};
      } else {
        write(dir / "in.raw", payload);
        c.inputs = {(dir / "in.raw").string()};
      }
      break;
    }
    case Kind::Brick:
      write(dir / "in.mipc", all);
      c.inputs = {(dir / "in.mipc").string()};
      break;
    case Kind::Cli:
    case Kind::Request:
    case Kind::Tf:
      throw Error("fuzz: the cli, request and tf targets have no files");
  }
  return c;
}

void check_engines(const Volume& v);

void run_load(Kind k, const uint8_t* data, size_t size, const fs::path& dir) {
  const Case c = unpack(k, data, size, dir);
  Loaded l;
  try {
    if (k == Kind::DicomNative) {  // what load_volume does in the process itself with a DICOM directory
      const std::string& in = c.inputs.front();
      std::optional<Loaded> native = read_native_dicom_dir(in, check_dicom_dir(in), c.options);
      if (!native) return;  // left to GDCM, in the reader child (the dicom_series target)
      l = std::move(*native);
    } else {
      l = load_volume(c.inputs, c.options);
    }
  } catch (const Error&) {
    return;  // refused with a message: the expected outcome for bad input
  }
  const Volume& v = l.volume;
  if (v.dims[0] < 2 || v.dims[1] < 2 || v.dims[2] < 2 || v.raw.size() != size_t(v.dims[0] * v.dims[1] * v.dims[2]))
    __builtin_trap();
  try {
    check_engines(v);
  } catch (const Error&) {  // e.g. a spacing so extreme that no view fits in fixed point: refused, not wrong
  }
}

void check_engines(const Volume& v) {
  ViewParams p;
  p.width = 24;
  p.height = 20;
  p.azimuth = 33;
  p.elevation = 21;
  const ViewSetup view = make_view(v.dims, v.spacing, p);
  const Image ref = render_reference(v, view);
  for (EngineLevel lvl : {EngineLevel::Blocked, EngineLevel::Skipping, EngineLevel::Parallel}) {
    EngineOptions o;
    o.level = lvl;
    o.block = 8;
    o.threads = 2;
    o.memory_limit = settings().memory_limit;
    const Engine e(v, o);
    if (e.render(view).raw != ref.raw) __builtin_trap();
  }
}

std::vector<std::string> split_args(const uint8_t* data, size_t size) {
  std::vector<std::string> args = {"mipcast"};
  std::string cur;
  for (size_t i = 0; i < size; ++i) {
    if (data[i] == 0) {
      args.push_back(cur);
      cur.clear();
    } else {
      cur.push_back(char(data[i]));
    }
  }
  args.push_back(cur);
  return args;
}

void run_cli(const uint8_t* data, size_t size) {
  const std::vector<std::string> args = split_args(data, size);
  if (args.size() > 64) return;
  std::vector<const char*> argv;
  for (const auto& a : args) argv.push_back(a.c_str());
  cli::Invocation inv;
  if (cli::parse_command_line(int(argv.size()), argv.data(), inv) >= 0) return;
  try {
    cli::check_options(inv);
  } catch (const Error&) {
  }
}

void run_request(const uint8_t* data, size_t size) {
  if (size > 4096) return;
  if (size > 0 && data[0] != '/') {  // a WebSocket request message: one line of JSON, a newline, the image if 200
    const std::string m(reinterpret_cast<const char*>(data), size);
    const std::string reply = cli::answer_message(m, data[0] != 'B');
    const size_t nl = reply.find('\n');
    if (nl == std::string::npos || reply.compare(0, 7, "{\"id\": ") != 0 || reply[nl - 1] != '}') __builtin_trap();
    const bool ok = reply.find("\"status\": 200,") != std::string::npos;
    if (!ok && (reply.find("\"status\": 400,") == std::string::npos || nl + 1 != reply.size())) __builtin_trap();
    if (ok && nl + 1 == reply.size()) __builtin_trap();
    return;
  }
  std::string body;
  const int status = cli::answer_request(std::string(reinterpret_cast<const char*>(data), size), body);
  if (status == 0 || status == 200 || status == 404) return;
  if (status != 400 && status != 409 && status != 503) __builtin_trap();
  if (body.empty() || body.back() != '\n' || std::count(body.begin(), body.end(), '\n') != 1) __builtin_trap();
}

void run_tf(const uint8_t* data, size_t size) {
  if (size > 65536) return;
  VrtParams p;
  try {
    p.tf = parse_transfer_function(std::string(reinterpret_cast<const char*>(data), size), "fuzz.json");
  } catch (const Error&) {
    return;
  }
  static const Volume v = make_phantom({12, 10, 9});
  static const Renderer fast(v, RendererOptions{EngineLevel::Parallel, 4, 1});
  ViewParams q;
  q.azimuth = 30;
  q.elevation = 20;
  q.width = 16;
  q.height = 12;
  const View view = fast.view(q);
  const ColorImage a = fast.render_vrt(view, p).image, b = render_vrt_reference(v, view.setup(), p);
  if (a.rgba.size() != b.rgba.size() || std::memcmp(a.rgba.data(), b.rgba.data(), a.rgba.size() * sizeof(float)) != 0)
    __builtin_trap();
}

}  // namespace mipcast::fuzz
