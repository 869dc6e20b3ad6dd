#include "options.hpp"

#include <cmath>
#include <cstring>
#include <new>
#include <regex>
#include <sstream>

#include "mipcast/error.hpp"

namespace mipcast::cli {

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  std::istringstream in(s);
  while (std::getline(in, cur, sep)) out.push_back(cur);
  if (!s.empty() && s.back() == sep) out.push_back("");
  return out;
}

int64_t parse_integer(const std::string& opt, const std::string& s) {
  static const std::regex re(R"(\d{1,9})");
  if (!std::regex_match(s, re)) throw Error(opt, "'" + s + "' is not a positive integer");
  return std::stoll(s);
}

double parse_number(const std::string& opt, const std::string& s) {
  size_t used = 0;
  double v = 0;
  try {
    v = std::stod(s, &used);
  } catch (...) {
    used = 0;
  }
  if (used == 0 || used != s.size() || !std::isfinite(v)) throw Error(opt, "'" + s + "' is not a number");
  return v;
}

std::string json_string(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\')
      o += '\\', o += c;
    else if (uint8_t(c) < 0x20)
      o += ' ';
    else
      o += c;
  }
  return o + "\"";
}

void check_frames(int frames, int max) {
  if (frames < 1 || frames > max) throw Error("frames", "must be in 1.." + std::to_string(max));
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

RendererOptions engine_options(const RenderOptions& r, const InputOptions& in) {
  RendererOptions o;
  o.level = parse_level(r.engine);
  o.block = r.block ? r.block : kDefaultBlock;
  o.threads = r.threads;
  o.simd_target = r.simd;
  o.memory_limit = in.memory_limit_bytes();
  o.path = parse_path(r.path);
  check_renderer_options(o);
  return o;
}

LoadOptions InputOptions::to_load_options() const {
  LoadOptions o;
  if (!raw_dims.empty()) o.raw_dims = parse_int3("--raw-dims", raw_dims);
  o.raw_type = raw_type;
  if (!spacing.empty()) o.spacing = parse_double3("--spacing", spacing);
  o.series_uid = series;
  o.memory_limit = memory_limit_bytes();
  return o;
}

size_t InputOptions::memory_limit_bytes() const {
  if (memory_limit.empty()) return 0;
  const int64_t mib = parse_integer("--memory-limit", memory_limit);
  if (mib < 1) throw Error("--memory-limit: must be at least 1 MiB");
  return size_t(mib) << 20;
}

std::array<int64_t, 3> parse_int3(const std::string& opt, const std::string& s) {
  const auto parts = split(s, ',');
  if (parts.size() != 3) throw Error(opt + ": expected three integers X,Y,Z, got '" + s + "'");
  return {parse_integer(opt, parts[0]), parse_integer(opt, parts[1]), parse_integer(opt, parts[2])};
}

std::array<double, 3> parse_double3(const std::string& opt, const std::string& s) {
  const auto parts = split(s, ',');
  if (parts.size() != 3) throw Error(opt + ": expected three numbers X,Y,Z, got '" + s + "'");
  std::array<double, 3> v;
  for (int a = 0; a < 3; ++a) {
    v[a] = parse_number(opt, parts[a]);
    if (!(v[a] > 0)) throw Error(opt + ": values must be > 0, got '" + s + "'");
  }
  return v;
}

void parse_size(const std::string& s, int& w, int& h) {
  static const std::regex re(R"((\d{1,6})(?:x(\d{1,6}))?)");
  std::smatch m;
  if (!std::regex_match(s, m, re)) throw Error("size", "expected WxH, got '" + s + "'");
  w = std::stoi(m[1]);
  h = m[2].matched ? std::stoi(m[2]) : w;
  if (w < 1 || h < 1) throw Error("size", "width and height must be at least 1");  // 0: ViewParams' default
}

void parse_window(const std::string& s, double& center, double& width) {
  const auto parts = split(s, ',');
  if (parts.size() != 2) throw Error("window", "expected CENTER,WIDTH, got '" + s + "'");
  center = parse_number("window", parts[0]);
  width = parse_number("window", parts[1]);
  if (!(width > 0)) throw Error("window", "width must be > 0");
}

Mode view_mode(const RenderOptions& r) {
  if (r.projection()) return parse_mode(r.mode);
  if (r.mode == "vrt" || r.mode == "dmip" || r.mode == "lmip" || r.mode == "mida") return Mode::Mip;
  throw Error("mode", "unknown mode '" + r.mode + "' (" + mode_list() + ")");
}

std::string mode_list() { return "mip, minip, aip, vrt, dmip, lmip, mida"; }

std::array<float, 3> background_of(const RenderOptions& r) {
  std::array<float, 3> bg{0, 0, 0};
  if (r.background.empty()) return bg;
  const auto b = split(r.background, ',');
  if (b.size() != 3) throw Error("--background: expected R,G,B, got '" + r.background + "'");
  for (size_t c = 0; c < 3; ++c) bg[c] = float(parse_number("--background", b[c]));
  return bg;
}

double lmip_threshold(const RenderOptions& r, const VolumeInfo& info) {
  if (!r.threshold.empty()) return parse_number("threshold", r.threshold);
  if (info.min_physical() <= -500 && info.min_physical() >= -3100) return 150;
  return (info.min_physical() + info.max_physical()) / 2;
}

ViewParams view_params(const RenderOptions& r, bool fit_by_default) {
  ViewParams p;
  p.azimuth = r.azimuth;
  p.elevation = r.elevation;
  p.perspective = r.perspective;
  p.distance = r.distance;
  if (r.zoom == "fit" || (r.zoom.empty() && fit_by_default && r.pixel_size == 0 && r.perspective == 0))
    p.zoom_fit = true;
  else if (!r.zoom.empty())
    p.zoom = parse_number("zoom", r.zoom);
  p.pixel_size = r.pixel_size;
  if (!r.size.empty()) parse_size(r.size, p.width, p.height);
  p.mode = view_mode(r);
  p.sampling = parse_sampling(r.sampling);
  p.oversample = r.oversample;
  p.slab = r.slab;
  p.slab_offset = r.slab_offset;
  if (!r.crop.empty()) {
    const auto parts = split(r.crop, ',');
    if (parts.size() != 6) throw Error("crop", "expected X0,X1,Y0,Y1,Z0,Z1, got '" + r.crop + "'");
    p.crop = true;
    for (int a = 0; a < 3; ++a) {
      p.crop_box.lo[a] = parse_integer("crop", parts[size_t(2 * a)]);
      p.crop_box.hi[a] = parse_integer("crop", parts[size_t(2 * a + 1)]);
    }
  }
  return p;
}

std::string error_message(const std::exception& ex) {
  if (dynamic_cast<const std::bad_alloc*>(&ex)) return "out of memory";
  const auto* err = dynamic_cast<const Error*>(&ex);
  if (!err) return ex.what();
  const Error& e = *err;
  // The library's parameter names as this command's options.
  static const std::pair<const char*, const char*> flags[] = {{"zoom", "--zoom"},
                                                              {"size", "--size"},
                                                              {"pixel size", "--pixel-size"},
                                                              {"mode", "--mode"},
                                                              {"block", "--block"},
                                                              {"threads", "--threads"},
                                                              {"simd target", "--simd"},
                                                              {"engine level", "--engine"},
                                                              {"path", "--path"},
                                                              {"raw dims", "--raw-dims"},
                                                              {"raw type", "--raw-type"},
                                                              {"spacing", "--spacing"},
                                                              {"fps", "--fps"},
                                                              {"frames", "--frames"},
                                                              {"slab", "--slab"},
                                                              {"slab offset", "--slab-offset"},
                                                              {"perspective", "--perspective"},
                                                              {"distance", "--distance"},
                                                              {"crop", "--crop"},
                                                              {"sampling", "--sampling"},
                                                              {"oversample", "--oversample"},
                                                              {"azimuth", "--azimuth"},
                                                              {"window", "--window"},
                                                              {"window preset", "--preset"},
                                                              {"transfer function", "--tf"},
                                                              {"tf shift", "--tf-shift"},
                                                              {"tf scale", "--tf-scale"},
                                                              {"shading", "--shading"},
                                                              {"background", "--background"},
                                                              {"depth cue", "--depth-cue"},
                                                              {"threshold", "--threshold"},
                                                              {"mida gamma", "--mida-gamma"}};
  for (const auto& [param, flag] : flags)
    if (e.parameter() == param) return std::string(flag) + ": " + e.detail();
  std::string m = e.what();
  if (const size_t at = m.find(kSpacingOverride); at != std::string::npos)
    m.replace(at, std::strlen(kSpacingOverride), "--spacing SX,SY,SZ overrides it");
  return m;
}

std::string transfer_function_list() {
  std::string s;
  for (const std::string& n : transfer_function_presets()) s += (s.empty() ? "" : ", ") + n;
  return s;
}

VrtParams vrt_params(const RenderOptions& r, const VolumeInfo& info, std::string& warning) {
  VrtParams p;
  const bool hu = info.min_physical() <= -500 && info.min_physical() >= -3100;
  p.tf = moved(load_transfer_function(r.tf.empty() ? (hu ? "ct-bone" : "mr-default") : r.tf), r.tf_shift, r.tf_scale);
  if (r.shading != "on" && r.shading != "off") throw Error("shading", "must be on or off, not '" + r.shading + "'");
  p.shading.on = r.shading == "on";
  p.background = background_of(r);
  check_vrt_params(p);
  warning = transfer_function_warning(p.tf, info);
  return p;
}

}  // namespace mipcast::cli
