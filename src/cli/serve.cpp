// mipcast serve: one volume, one page and a small HTTP API (docs/viewer.md), over cpp-httplib, and frames as
// WebSocket messages (ws.hpp). A newer request of the same page (HTTP) or connection (WebSocket) supersedes the
// older render, so a fast drag never queues stale frames.
#include "serve.hpp"

#include <httplib.h>
#include <pthread.h>
#include <signal.h>
#include <turbojpeg.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <future>
#include <iomanip>
#include <iostream>
#include <list>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <thread>
#include <tuple>

#include "mipcast/encode.hpp"
#include "mipcast/error.hpp"
#include "mipcast/movie.hpp"
#include "mipcast/vrt.hpp"
#include "mipcast/window.hpp"
#include "modes.hpp"
#include "open.hpp"
#include "progress.hpp"
#include "web_assets.hpp"
#include "ws.hpp"

namespace mipcast::cli {

namespace {

namespace fs = std::filesystem;

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

/// How the server names its input to clients: the file or folder name, never its path on the server.
std::string client_name(const std::string& input) {
  if (input.rfind("phantom:", 0) == 0) return input;
  fs::path p = fs::path(input).lexically_normal();
  if (!p.has_filename()) p = p.parent_path();  // "dir/"
  return p.filename().empty() ? input : p.filename().string();
}

/// An error for the client, naming the request's parameter ("pixel-size: ..."): the library's parameter names
/// that a request spells otherwise; the others it spells as the library does.
std::string client_message(const Error& e) {
  static const std::pair<const char*, const char*> names[] = {
      {"pixel size", "pixel-size"}, {"slab offset", "slab-offset"}, {"window preset", "preset"},
      {"transfer function", "tf"},  {"tf shift", "tf-shift"},       {"tf scale", "tf-scale"},
      {"background", "background"}, {"depth cue", "depth-cue"},     {"mida gamma", "mida-gamma"}};
  std::string m = e.what();
  for (const auto& [param, name] : names)
    if (e.parameter() == param) m = std::string(name) + ": " + e.detail();
  for (char& ch : m)  // a value echoed in the message stays on one line
    if (uint8_t(ch) < 0x20 || ch == 0x7f) ch = '?';
  return m;
}

/// Whether the pixels of `mode` each come from one sample, which has a depth (picking, the depth colour).
bool has_depth(const std::string& mode) { return mode == "mip" || mode == "minip" || mode == "dmip" || mode == "lmip"; }

/// The view parameters of a request, as the render command's options (the same defaults and checks).
const std::set<std::string> kViewParams = {"azimuth",  "elevation", "size",        "zoom",      "pixel-size",
                                           "mode",     "slab",      "slab-offset", "crop",      "perspective",
                                           "distance", "window",    "preset",      "sampling",  "oversample",
                                           "tf",       "tf-shift",  "tf-scale",    "shading",   "background",
                                           "tf-json",  "display",   "depth-cue",   "threshold", "mida-gamma"};

/// The most bytes of a transfer function a request may carry (tf-json; an HTTP request line has at most 8 KiB).
constexpr size_t kMaxTfJson = 8192;

/// The transfer function a request carries in `tf-json` (the JSON file form of docs/vrt.md), if any; throws Error
/// naming tf-json. The server reads no file a request names: a function travels in the request itself.
std::optional<TransferFunction> request_tf(const httplib::Request& q) {
  if (!q.has_param("tf-json")) return std::nullopt;
  if (q.has_param("tf")) throw Error("tf and tf-json are mutually exclusive");
  const std::string json = q.get_param_value("tf-json");
  if (json.size() > kMaxTfJson) throw Error("tf-json: at most " + std::to_string(kMaxTfJson) + " bytes");
  return parse_transfer_function(json, "tf-json");
}

double number(const httplib::Request& q, const std::string& name) {
  return parse_number(name, q.get_param_value(name.c_str()));
}

RenderOptions request_options(const httplib::Request& q, const RenderOptions& base,
                              const std::set<std::string>& extra) {
  for (const auto& [name, value] : q.params)
    if (!kViewParams.count(name) && !extra.count(name)) throw Error("unknown parameter '" + name + "'");
  RenderOptions r = base;
  auto text = [&](const char* name, std::string& field) {
    if (q.has_param(name)) field = q.get_param_value(name);
  };
  auto num = [&](const char* name, double& field) {
    if (q.has_param(name)) field = number(q, name);
  };
  num("azimuth", r.azimuth);
  num("elevation", r.elevation);
  num("pixel-size", r.pixel_size);
  num("slab", r.slab);
  num("slab-offset", r.slab_offset);
  num("perspective", r.perspective);
  num("distance", r.distance);
  text("size", r.size);
  text("zoom", r.zoom);
  text("mode", r.mode);
  text("crop", r.crop);
  text("window", r.window);
  text("preset", r.preset);
  text("sampling", r.sampling);
  text("tf", r.tf);
  num("tf-shift", r.tf_shift);
  num("tf-scale", r.tf_scale);
  text("shading", r.shading);
  text("background", r.background);
  num("depth-cue", r.depth_cue);
  text("threshold", r.threshold);
  num("mida-gamma", r.mida_gamma);
  if (q.has_param("tf")) {  // the server reads no file of a request's naming: presets only
    const auto names = transfer_function_presets();
    if (std::find(names.begin(), names.end(), r.tf) == names.end())
      throw Error("tf: unknown preset '" + r.tf + "' (" + transfer_function_list() + ")");
  }
  if (q.has_param("oversample")) {
    const double n = number(q, "oversample");
    if (n != std::floor(n)) throw Error("oversample", "must be an integer");
    r.oversample = int(std::clamp(n, 0.0, kMaxOversample + 1.0));  // the library checks the range
  }
  if (!r.window.empty() && !r.preset.empty()) throw Error("window and preset are mutually exclusive");
  request_tf(q);  // checked whatever the mode
  const std::string display = q.has_param("display") ? q.get_param_value("display") : "grey";
  if (display != "grey" && display != "depth") throw Error("display: unknown '" + display + "' (grey, depth)");
  if (display == "depth" && !has_depth(r.mode))
    throw Error("display: depth is for mip, minip, dmip and lmip, not " + r.mode);
  return r;
}

/// The view and display options of a request without the parameters that do not change the image's values.
std::string view_key(const httplib::Request& q) {
  std::string key;
  for (const auto& [name, value] : q.params)
    if (kViewParams.count(name) && name != "window" && name != "preset") key += name + "=" + value + "&";
  return key;
}

std::string encode_jpeg(int width, int height, const std::vector<uint8_t>& pixels, int quality, bool rgb = false) {
  tjhandle h = tjInitCompress();
  if (!h) throw Error("jpeg: cannot initialise the encoder");
  unsigned char* buf = nullptr;
  unsigned long size = 0;
  const int rc = tjCompress2(h, pixels.data(), width, 0, height, rgb ? TJPF_RGB : TJPF_GRAY, &buf, &size,
                             rgb ? TJSAMP_420 : TJSAMP_GRAY, quality, TJFLAG_FASTDCT);
  std::string out;
  if (rc == 0) out.assign(reinterpret_cast<const char*>(buf), size);
  tjFree(buf);
  tjDestroy(h);
  if (rc != 0) throw Error("jpeg: encoding failed");
  return out;
}

/// The colours of depth in the depth-coloured display, near to far (as scripts/plot_depth.py): orange, pale green,
/// blue, linear between them.
constexpr float kDepthColors[3][3] = {{1.0f, 0.55f, 0.1f}, {0.75f, 1.0f, 0.6f}, {0.25f, 0.5f, 1.0f}};

/// The depth-coloured display of a MIP or MinIP (docs/viewer.md): each pixel's windowed grey value times 1.15 times
/// the colour of its depth, t = (depth - near) / (far - near) clamped to [0, 1], near and far the 1st and 99th
/// percentiles (nearest rank) of the image's depths; black where the pixel has no sample. 8-bit RGB.
std::vector<uint8_t> depth_colored(const std::vector<uint8_t>& gray, const DepthImage& d, double& near, double& far) {
  std::vector<float> seen;
  for (const float v : d.mm)
    if (std::isfinite(v)) seen.push_back(v);
  near = 0;
  far = 1;
  if (!seen.empty()) {
    auto rank = [&](double p) {
      const auto at = seen.begin() + std::ptrdiff_t(std::lround(p * double(seen.size() - 1)));
      std::nth_element(seen.begin(), at, seen.end());
      return double(*at);
    };
    near = rank(0.01);
    far = rank(0.99);
  }
  const double span = std::max(far - near, 1e-6);
  std::vector<uint8_t> rgb(3 * gray.size(), 0);
  for (size_t i = 0; i < gray.size(); ++i) {
    if (!std::isfinite(d.mm[i])) continue;
    const double x = 2 * std::clamp((d.mm[i] - near) / span, 0.0, 1.0);
    const int k = std::min(int(x), 1);
    const double fr = x - k, g = gray[i] / 255.0 * 1.15;
    for (int ch = 0; ch < 3; ++ch) {
      const double colour = kDepthColors[k][ch] * (1 - fr) + kDepthColors[k + 1][ch] * fr;
      rgb[3 * i + size_t(ch)] = uint8_t(std::lround(255 * std::clamp(colour * g, 0.0, 1.0)));
    }
  }
  return rgb;
}

/// The point at `depth` mm from the viewer on the ray of pixel (c, r) of `s` (docs/viewer.md, "Picking"): in mm, in
/// the volume frame of docs/geometry.md (LPS axes, origin at the volume's centre).
Vec3 ray_point(const ViewSetup& s, int c, int r, double depth) {
  const double R = std::sqrt(s.C[0] * s.C[0] + s.C[1] * s.C[1] + s.C[2] * s.C[2]);
  const double W = s.width, H = s.height;
  Vec3 x{};
  if (!s.perspective) {
    const double a = (c + 0.5 - W / 2) * s.pixel, b = (H / 2 - r - 0.5) * s.pixel;
    for (int k = 0; k < 3; ++k) x[k] = a * s.cam.r[k] + b * s.cam.u[k] + (depth - R) * s.cam.f[k];
    return x;
  }
  const double a = (c + 0.5 - W / 2) * s.tan_pixel, b = (H / 2 - r - 0.5) * s.tan_pixel;
  Vec3 dir{};
  double len = 0, eye = 0;
  for (int k = 0; k < 3; ++k) {
    dir[k] = s.cam.f[k] + a * s.cam.r[k] + b * s.cam.u[k];
    len += dir[k] * dir[k];
    eye += s.eye[k] * s.eye[k];
  }
  const double t = (depth + std::sqrt(eye) - R) / std::sqrt(len);
  for (int k = 0; k < 3; ++k) x[k] = s.eye[k] + t * dir[k];
  return x;
}

/// The volume rendering parameters of a request: those of the render command, with the transfer function of
/// `tf-json` when it has one.
VrtParams request_vrt(const httplib::Request& q, const RenderOptions& r, const VolumeInfo& info, std::string& warning) {
  const auto tf = request_tf(q);
  RenderOptions preset = r;  // with tf-json, its function replaces the default one, and the shift and scale move it
  if (tf) preset.tf_shift = 0, preset.tf_scale = 1;
  VrtParams p = vrt_params(preset, info, warning);
  if (tf) {
    p.tf = moved(*tf, r.tf_shift, r.tf_scale);
    check_vrt_params(p);
    warning = transfer_function_warning(p.tf, info);
  }
  return p;
}

/// A render request's format (png, npy, jpeg) and JPEG quality.
void image_format(const httplib::Request& q, std::string& format, int& quality) {
  format = q.has_param("format") ? q.get_param_value("format") : "png";
  if (format != "png" && format != "npy" && format != "jpeg")
    throw Error("format: unknown '" + format + "' (png, npy, jpeg)");
  quality = 80;
  if (q.has_param("quality")) {
    const double qv = number(q, "quality");
    if (qv < 1 || qv > 100 || qv != std::floor(qv)) throw Error("quality: must be an integer in 1..100");
    quality = int(qv);
  }
}

/// At most kWorkers connections are served at once and kPending more wait for a worker; when that many are
/// taken, the accept loop waits, and further clients wait in the kernel's listen backlog.
constexpr size_t kWorkers = 8, kPending = 24;
/// The largest image side served (a render runs to its end even when its client has gone).
constexpr int kMaxSide = 4096;

class BoundedQueue : public httplib::TaskQueue {
 public:
  BoundedQueue() : pool_(kWorkers) {}
  void enqueue(std::function<void()> fn) override {
    {
      std::unique_lock lock(mu_);
      room_.wait(lock, [&] { return taken_ < kWorkers + kPending; });
      ++taken_;
    }
    pool_.enqueue([this, fn = std::move(fn)] {
      fn();
      {
        const std::lock_guard lock(mu_);
        --taken_;
      }
      room_.notify_one();
    });
  }
  void shutdown() override { pool_.shutdown(); }

 private:
  httplib::ThreadPool pool_;
  std::mutex mu_;
  std::condition_variable room_;
  size_t taken_ = 0;
};

class Server : public WsHandler {
 public:
  Server(std::unique_ptr<Renderer> renderer, const std::string& input, const RenderOptions& base)
      : renderer_(std::move(renderer)), input_(client_name(input)), base_(base) {
    if (input != input_) {  // the input's folder on the server: not for clients
      std::error_code ec;
      for (const fs::path& p : {fs::path(input), fs::absolute(input, ec), fs::weakly_canonical(input, ec)}) {
        std::string s = p.lexically_normal().string();
        while (s.size() > 1 && s.back() == '/') s.pop_back();
        if (!s.empty()) server_paths_.insert(s);
      }
    }
  }

  /// The port of the WebSocket listener, announced by /api/info (0: none).
  void set_ws_port(int port) { ws_port_ = port; }

  /// A WebSocket request: its reply is one line of JSON (the request's id, the status and either the error or
  /// the image's type and headers), a newline, and the image.
  WsReply answer(const std::string& message, bool text, const std::atomic<bool>& cancel, FramePace& pace) override {
    httplib::Request q;
    if (text) httplib::detail::parse_query_text(message, q.params);
    Frame f;
    std::string error;
    const int status = guarded(error, [&] {
      if (!text) throw Error("a request is a text message: the query of /api/render");
      f = frame(q, "", &cancel, pace);
    });
    if (status == 409) return {};
    std::string head = "{\"id\": " + json_string(q.get_param_value("id")) + ", \"status\": " + std::to_string(status);
    if (status != 200) {
      head += ", \"error\": " + json_string(error);
    } else {
      head += ", \"type\": " + json_string(f.type) + ", \"headers\": {";
      for (size_t i = 0; i < f.headers.size(); ++i)
        head += (i ? ", " : "") + json_string(f.headers[i].first) + ": " + json_string(f.headers[i].second);
      head += "}";
    }
    return {head + "}", std::move(f.body)};
  }

  bool moving(const std::string& message) const override {  // parsed as answer() parses it
    httplib::Request q;
    httplib::detail::parse_query_text(message, q.params);
    return q.get_param_value("format") == "jpeg";
  }

  /// Answers a GET of one API path (the routes' handlers, also used without a socket by answer_request).
  bool answer(const std::string& path, const httplib::Request& q, httplib::Response& res) {
    if (path == "/api/info")
      res.set_content(info_json(), "application/json");
    else if (path == "/api/render")
      guarded(res, [&] { render(q, res); });
    else if (path == "/api/probe")
      guarded(res, [&] { probe(q, res); });
    else if (path == "/api/movie")
      guarded(res, [&] { movie(q, res); });
    else if (path == "/api/pick")
      guarded(res, [&] { pick(q, res); });
    else if (path == "/api/histogram")
      guarded(res, [&] { histogram(q, res); });
    else if (path == "/api/tf")
      guarded(res, [&] { tf_file(q, res); });
    else
      return false;
    return true;
  }

  void routes(httplib::Server& svr) {
    for (const WebAsset& a : web_assets())
      svr.Get(a.path, [a](const httplib::Request&, httplib::Response& res) {
        res.set_content(std::string(a.data, a.size), a.type);
        res.set_header("Cache-Control", "no-cache");
      });
    for (const char* path :
         {"/api/info", "/api/render", "/api/probe", "/api/movie", "/api/pick", "/api/histogram", "/api/tf"})
      svr.Get(path, [this, path](const httplib::Request& q, httplib::Response& res) { answer(path, q, res); });
  }

  /// Starts making the reduced volumes of `mode`'s moving frames (else the first moving frame starts it).
  void prepare_moving_frames(Mode mode) {
    for (const int factor : {2, 4}) reduced(mode, factor);
  }

 private:
  /// Runs `f`; an exception becomes a status and a one-line message (409: superseded by a newer request).
  /// `m` with the input's path on the server replaced by its name.
  std::string redacted(std::string m) const {
    for (auto p = server_paths_.rbegin(); p != server_paths_.rend(); ++p)  // longest first among prefixes
      for (size_t at = m.find(*p); at != std::string::npos; at = m.find(*p, at + input_.size()))
        m.replace(at, p->size(), input_);
    return m;
  }

  template <class F>
  int guarded(std::string& message, const F& f) const {
    const int status = guarded_status(message, f);
    message = redacted(message);
    return status;
  }

  template <class F>
  static int guarded_status(std::string& message, const F& f) {
    try {
      f();
      return 200;
    } catch (const CancelledError&) {
      message = "superseded by a newer request of this client";
      return 409;
    } catch (const MemoryError& e) {
      message = client_message(e);
      return 503;
    } catch (const Error& e) {
      message = client_message(e);
      return 400;
    } catch (const std::exception& e) {
      message = std::string("internal error: ") + e.what();
      return 500;
    }
  }

  template <class F>
  void guarded(httplib::Response& res, const F& f) const {
    std::string message;
    const int status = guarded(message, f);
    if (status == 200) return;
    res.status = status;
    res.set_content(message + "\n", "text/plain");
  }

  std::string info_json() const {
    const VolumeInfo& v = renderer_->info();
    std::ostringstream o;
    o << std::setprecision(10) << "{\"input\": " << json_string(input_) << ", \"dims\": [" << v.dims[0] << ", "
      << v.dims[1] << ", " << v.dims[2] << "], \"spacing\": [" << v.spacing[0] << ", " << v.spacing[1] << ", "
      << v.spacing[2] << "], \"type\": \"" << type_name(v.type) << "\", \"range\": [" << v.min_physical() << ", "
      << v.max_physical() << "], \"exact\": " << (v.map.exact ? "true" : "false") << ", \"units\": \""
      << (looks_like_hu(v.min_physical()) ? "HU" : "") << "\", \"presets\": [";
    bool first = true;
    for (const WindowPreset& p : window_presets()) {
      o << (first ? "" : ", ") << "{\"name\": " << json_string(p.name) << ", \"center\": " << p.center
        << ", \"width\": " << p.width << ", \"use\": " << json_string(p.use) << "}";
      first = false;
    }
    const int64_t largest = std::max({v.dims[0], v.dims[1], v.dims[2]});
    o << "], \"modes\": [\"mip\", \"minip\", \"aip\", \"vrt\", \"dmip\", \"lmip\", \"mida\"], \"depth_modes\": "
         "[\"mip\", \"minip\"]";
    o << ", \"tf_presets\": [";
    first = true;
    for (const std::string& name : transfer_function_presets()) {
      const TransferFunction tf = transfer_function_preset(name);
      o << (first ? "" : ", ") << "{\"name\": " << json_string(name) << ", \"units\": " << json_string(tf.units)
        << ", \"suits\": " << (transfer_function_warning(tf, v).empty() ? "true" : "false") << "}";
      first = false;
    }
    std::string warning;
    o << "], \"tf_default\": " << json_string(vrt_params(RenderOptions{}, v, warning).tf.name)
      << ", \"depth_colors\": [";
    for (int k = 0; k < 3; ++k)
      o << (k ? ", " : "") << "[" << kDepthColors[k][0] << ", " << kDepthColors[k][1] << ", " << kDepthColors[k][2]
        << "]";
    o << "], \"frame\": \"LPS\", \"default_size\": [" << largest << ", " << largest
      << "], \"simd\": " << json_string(renderer_->simd_target()) << ", \"threads\": " << renderer_->threads()
      << ", \"websocket\": ";
    if (ws_port_)
      o << ws_port_;
    else
      o << "null";
    o << "}";
    return o.str();
  }

  /// The view of a request, checked as the render command checks it, and at most kMaxSide pixels a side; with
  /// 1/`scale` of its pixels per axis (the same field of view, pixels `scale` times larger).
  View view_of(const RenderOptions& r, int scale = 1) const {
    ViewParams p = view_params(r, true);
    if (scale > 1) {
      if (p.width == 0 || p.height == 0) {  // the default size
        const auto& d = renderer_->info().dims;
        p.width = p.height = int(std::max({d[0], d[1], d[2]}));
      }
      p.width = std::max(1, (p.width + scale / 2) / scale);
      p.height = std::max(1, (p.height + scale / 2) / scale);
      p.pixel_size *= scale;
    }
    const View v = renderer_->view(p);
    if (v.width() > kMaxSide || v.height() > kMaxSide)
      throw Error("size: at most " + std::to_string(kMaxSide) + "x" + std::to_string(kMaxSide) + " in the viewer");
    return v;
  }

  /// Renders for `client` (cancelling that client's previous render still running), or until `outside` is set,
  /// and keeps the image for probes of the same view; with `by` (a reduced renderer's view) instead of the volume's.
  std::shared_ptr<const Image> render_image(const View& view, const std::string& key, const std::string& client,
                                            double& ms, const std::atomic<bool>* outside = nullptr,
                                            const Renderer* by = nullptr) {
    auto cancel = std::make_shared<std::atomic<bool>>(false);
    if (!client.empty()) {
      const std::lock_guard lock(mu_);
      auto& slot = running_[client];
      if (slot) slot->store(true);
      slot = cancel;
    }
    RenderControl c;
    c.cancel = outside ? outside : cancel.get();
    auto release = [&] {
      if (client.empty()) return;
      const std::lock_guard lock(mu_);
      auto it = running_.find(client);
      if (it != running_.end() && it->second == cancel) running_.erase(it);
    };
    RenderResult res;
    try {
      res = (by ? *by : *renderer_).render(view, c);
    } catch (...) {
      release();
      throw;
    }
    release();
    ms = res.stats.seconds * 1e3;
    auto img = std::make_shared<const Image>(std::move(res.image));
    const std::lock_guard lock(mu_);
    cache_.emplace_front(key, img);
    if (cache_.size() > 8) cache_.pop_back();
    return img;
  }

  /// A volume rendering request: an RGB PNG or JPEG, or the float32 RGBA values as .npy (not cached: each is
  /// rendered).
  struct Frame;
  /// The parameters of a request's mode beyond the projections (modes.hpp), with its tf-json (vrt, mida).
  ModeParams request_mode(const httplib::Request& q, const RenderOptions& r) const {
    ModeParams p = mode_params(r, renderer_->info());
    if (r.vrt()) p.vrt = request_vrt(q, r, renderer_->info(), p.warning);
    if (r.mode == "mida" && q.has_param("tf-json")) {
      p.mida.tf = moved(*request_tf(q), r.tf_shift, r.tf_scale);
      p.mida_grey = false;
      check_mida_params(p.mida);
    }
    return p;
  }

  /// The image of a mode beyond the projections (modes.hpp); a moving frame with fewer pixels (the volume itself,
  /// fewer rays).
  Frame mode_frame(const httplib::Request& q, const RenderOptions& r, const std::atomic<bool>* cancel, FramePace& pace,
                   int scale, int quality, const std::string& format);

  /// A rendered, encoded image and its headers (the same for an HTTP reply and a WebSocket message).
  struct Frame {
    std::string body, type;
    std::vector<std::pair<std::string, std::string>> headers;
  };

  /// The renderer of the volume reduced by `factor` (2 or 4) for `mode`'s moving frames, once made: the first call
  /// starts making it in the background (nullptr until it is ready, or when the volume cannot be reduced).
  const Renderer* reduced(Mode mode, int factor) {
    std::shared_future<std::shared_ptr<const Renderer>> made;
    {
      const std::lock_guard lock(mu_);
      auto& slot = reduced_[{int(mode), factor}];
      if (!slot.valid())
        slot = std::async(std::launch::async, [this, mode, factor]() -> std::shared_ptr<const Renderer> {
                 try {
                   return std::make_shared<const Renderer>(renderer_->reduced(
                       factor, mode, RendererOptions{EngineLevel::Parallel, kDefaultBlock, renderer_->threads()}));
                 } catch (const std::exception&) {
                   return nullptr;  // too small to reduce, a part, or no memory: full-volume frames
                 }
               }).share();
      made = slot;
    }
    return made.wait_for(std::chrono::seconds(0)) == std::future_status::ready ? made.get().get() : nullptr;
  }

  /// The view `v` (with 1/`scale` of the pixels) of the volume reduced by `scale`, whose volume is `low`: the same
  /// camera, pixel size (or perspective eye) and slab; the crop box in the reduced voxels whose cells hold its voxels.
  static ViewParams reduced_params(const View& v, int scale, const VolumeInfo& low) {
    ViewParams p = v.params();
    p.width = v.width();
    p.height = v.height();
    if (p.perspective > 0) {
      p.distance = v.setup().eye_distance;
    } else {
      p.pixel_size = v.setup().pixel;
      p.zoom = 1;
      p.zoom_fit = false;
    }
    for (size_t a = 0; p.crop && a < 3; ++a) {
      const int64_t pad = reduced_pad(v.setup().dims[a], scale);
      p.crop_box.lo[a] = std::min((p.crop_box.lo[a] + pad) / scale, low.dims[a] - 1);
      p.crop_box.hi[a] = std::min((p.crop_box.hi[a] + pad) / scale, low.dims[a] - 1);
    }
    return p;
  }

  /// The scales of FramePace: 1/1, 1/2 and 1/4 of the pixels per axis.
  static constexpr int kScales[3] = {1, 2, 4};

  /// What a frame of `pace`'s client costs at scale index i (ms): as measured in its last 8 frames, else from the
  /// scale measured last, as if the time went with the samples (0: nothing measured): the pixels, and the planes of
  /// the volume reduced by the scale.
  static double estimate(const FramePace& pace, int i) {
    if (pace.ms[size_t(i)] > 0 && pace.frames - pace.at[size_t(i)] < 8) return pace.ms[size_t(i)];
    int last = -1;
    for (int k = 0; k < 3; ++k)
      if (pace.ms[size_t(k)] > 0 && (last < 0 || pace.at[size_t(k)] > pace.at[size_t(last)])) last = k;
    if (last < 0) return 0;
    const double ratio = double(kScales[last]) / kScales[i];
    return pace.ms[size_t(last)] * ratio * ratio * ratio;
  }

  /// The scale and JPEG quality of a moving frame with a `budget` of render and encode time (ms), from what its
  /// client's frames cost lately: the most pixels whose cost fits, else the cheapest (the most pixels among equals:
  /// a render may cost about the same at 1/4 as at 1/2, e.g. when it is bound by reading the volume); and the quality
  /// asked for, 10 more when the cost is at most half the budget, 30 less (at least 30) when it does not fit.
  static void adapt(const FramePace& pace, double budget, int& scale, int& quality) {
    int pick = -1;
    for (int i = 0; i < 3 && pick < 0; ++i)
      if (estimate(pace, i) <= budget) pick = i;
    if (pick < 0) {
      pick = 0;
      for (int i = 1; i < 3; ++i)
        if (estimate(pace, i) < 0.8 * estimate(pace, pick)) pick = i;
    }
    scale = kScales[pick];
    const double cost = estimate(pace, pick);
    if (cost <= budget / 2)
      quality = std::min(100, quality + 10);
    else if (cost > budget)
      quality = std::max(30, quality - 30);
  }

  /// Takes a frame's render and encode time at `scale` into `pace`.
  static void measured(FramePace& pace, int scale, double ms) {
    const size_t i = scale == 1 ? 0 : scale == 2 ? 1 : 2;
    const bool fresh = pace.ms[i] > 0 && pace.frames - pace.at[i] < 8;
    pace.ms[i] = fresh ? (pace.ms[i] + ms) / 2 : ms;
    pace.at[i] = ++pace.frames;
  }

  /// The image of a render request. A WebSocket request gives `cancel`, which stops the render, and may carry an
  /// `id`; an HTTP request may carry a `client`, whose newer request stops it. A moving frame (jpeg) with a
  /// `budget` adapts its resolution and quality to the client's `pace`, which every frame updates.
  Frame frame(const httplib::Request& q, const std::string& client, const std::atomic<bool>* cancel, FramePace& pace) {
    const RenderOptions r = request_options(q, base_, {"format", "quality", "budget", cancel ? "id" : "client"});
    const double budget = q.has_param("budget") ? number(q, "budget") : 0;
    if (q.has_param("budget") && !(budget > 0 && budget <= 10000)) throw Error("budget: must be in (0, 10000] ms");
    std::string format;
    int quality = 0;
    image_format(q, format, quality);
    int scale = 1;
    if (budget > 0 && format == "jpeg") adapt(pace, budget, scale, quality);
    if (!r.projection()) return mode_frame(q, r, cancel, pace, scale, quality, format);
    const View view = view_of(r, scale);
    if (budget > 0) prepare_moving_frames(view.params().mode);
    const Renderer* low = scale > 1 ? reduced(view.params().mode, scale) : nullptr;
    double render_ms = 0;
    const std::string key = view_key(q) + "scale=" + std::to_string(scale);
    const View used = low ? low->view(reduced_params(view, scale, low->info())) : view;
    const auto img = render_image(used, key, client, render_ms, cancel, low);
    std::optional<DepthImage> depth;  // display=depth: the depth of each pixel's sample, in the render's time
    if (q.get_param_value("display") == "depth") {
      const auto t = std::chrono::steady_clock::now();
      RenderControl c;
      c.cancel = cancel;
      depth = (low ? *low : *renderer_).depth(used, *img, c);
      render_ms += ms_since(t);
    }
    const auto t0 = std::chrono::steady_clock::now();
    Frame f;
    Window w;
    std::ostringstream range;
    if (format == "npy") {
      f.body = depth ? encode_npy_f32(depth->height, depth->width, 1, depth->mm) : encode_npy(*img);
    } else {
      w = display_window(r, *img, renderer_->info(), false);
      const std::vector<uint8_t> gray = window_image(*img, w);
      if (depth) {
        double near = 0, far = 0;
        const std::vector<uint8_t> rgb = depth_colored(gray, *depth, near, far);
        range << std::setprecision(6) << near << "," << far;
        f.body = format == "png" ? encode_png_rgb(img->width, img->height, rgb)
                                 : encode_jpeg(img->width, img->height, rgb, quality, true);
      } else {
        f.body = format == "png" ? encode_png(img->width, img->height, gray)
                                 : encode_jpeg(img->width, img->height, gray, quality);
      }
    }
    f.type = format == "png" ? "image/png" : format == "jpeg" ? "image/jpeg" : "application/octet-stream";
    std::ostringstream win, ms1, ms2;
    win << std::setprecision(10) << w.center << "," << w.width;
    ms1 << std::fixed << std::setprecision(3) << render_ms;
    const double encode_ms = ms_since(t0);
    ms2 << std::fixed << std::setprecision(3) << encode_ms;
    measured(pace, scale, render_ms + encode_ms);
    f.headers = {{"X-Render-Ms", ms1.str()}, {"X-Encode-Ms", ms2.str()}, {"X-Scale", std::to_string(scale)}};
    if (format == "jpeg") f.headers.emplace_back("X-Quality", std::to_string(quality));
    if (format != "npy") f.headers.emplace_back("X-Window", win.str());
    if (depth && format != "npy") f.headers.emplace_back("X-Depth-Range", range.str());
    f.headers.emplace_back("X-Image-Size", std::to_string(img->width) + "x" + std::to_string(img->height));
    return f;
  }

  void render(const httplib::Request& q, httplib::Response& res) {
    const std::string client = q.get_param_value("client");
    FramePace pace;
    if (!client.empty()) {
      const std::lock_guard lock(mu_);
      if (auto it = paces_.find(client); it != paces_.end()) pace = it->second;
    }
    Frame f = frame(q, client, nullptr, pace);
    if (!client.empty()) {
      const std::lock_guard lock(mu_);
      if (paces_.size() >= 256 && !paces_.count(client)) paces_.clear();  // bounded: clients come and go
      paces_[client] = pace;
    }
    for (const auto& [name, value] : f.headers) res.set_header(name, value);
    res.set_header("Access-Control-Expose-Headers",
                   "X-Render-Ms, X-Encode-Ms, X-Window, X-Image-Size, X-Scale, X-Quality, X-Depth-Range, X-Warning");
    res.set_header("Cache-Control", "no-store");
    if (f.type == "application/octet-stream")
      res.set_header("Content-Disposition", "attachment; filename=\"mipcast-view.npy\"");
    res.set_content(std::move(f.body), f.type);
  }

  /// The full-resolution image of request `q`'s view: the one kept by its frame, else rendered.
  std::shared_ptr<const Image> kept_image(const httplib::Request& q, const View& view) {
    const std::string key = view_key(q) + "scale=1";  // as frame() keeps it
    {
      const std::lock_guard lock(mu_);
      for (const auto& [k, i] : cache_)
        if (k == key) return i;
    }
    double ms = 0;
    return render_image(view, key, "", ms);
  }

  void probe(const httplib::Request& q, httplib::Response& res) {
    const RenderOptions r = request_options(q, base_, {"c", "r", "client"});
    if (!q.has_param("c") || !q.has_param("r")) throw Error("probe: needs the pixel's c and r");
    if (r.vrt()) throw Error("mode: probe is for the projections (mip, minip, aip), not vrt");
    const double c = number(q, "c"), row = number(q, "r");
    const auto img = kept_image(q, view_of(r));
    const bool inside =
        c >= 0 && row >= 0 && c < img->width && row < img->height && c == std::floor(c) && row == std::floor(row);
    std::ostringstream o;
    o << std::setprecision(10) << "{\"inside\": " << (inside ? "true" : "false");
    if (inside) {
      const int32_t v = img->value(int(c), int(row));
      o << ", \"value\": " << v << ", \"physical\": " << img->map.physical(v) << ", \"units\": \""
        << (looks_like_hu(renderer_->info().min_physical()) ? "HU" : "") << "\"";
    }
    o << "}";
    res.set_content(o.str(), "application/json");
  }

  /// The sample that gave pixel (x, y) of a MIP or MinIP view: its value, its distance from the viewer and its
  /// position (docs/viewer.md, "Picking").
  void pick(const httplib::Request& q, httplib::Response& res) {
    const RenderOptions r = request_options(q, base_, {"x", "y"});
    if (!has_depth(r.mode)) throw Error("mode: pick is for mip, minip, dmip and lmip, not " + r.mode);
    if (!q.has_param("x") || !q.has_param("y")) throw Error("pick: needs the pixel's x and y");
    const double x = number(q, "x"), y = number(q, "y");
    const View view = view_of(r);
    for (const auto& [name, v, n] : {std::tuple{"x", x, view.width()}, std::tuple{"y", y, view.height()}})
      if (v < 0 || v >= n || v != std::floor(v))
        throw Error(std::string(name) + ": must be an integer in 0.." + std::to_string(n - 1) + " (the image's " +
                    (name[0] == 'x' ? "columns" : "rows") + ")");
    std::shared_ptr<const Image> img;
    DepthImage depth;
    if (r.projection()) {
      img = kept_image(q, view);
      depth = renderer_->depth(view, *img);
    } else {
      ModeParams p = mode_params(r, renderer_->info());
      img = std::make_shared<const Image>(render_mode(*renderer_, view, p, r, {}, &depth).image);
    }
    const int c = int(x), row = int(y);
    const double d = depth.mm[size_t(row) * size_t(depth.width) + size_t(c)];
    const VolumeInfo& v = renderer_->info();
    std::ostringstream o;
    o << std::setprecision(10) << "{\"x\": " << c << ", \"y\": " << row
      << ", \"hit\": " << (std::isfinite(d) ? "true" : "false");
    if (std::isfinite(d)) {
      const Vec3 p = ray_point(view.setup(), c, row, d);
      const int32_t value = img->value(c, row);
      o << ", \"value\": " << value << ", \"physical\": " << img->map.physical(value) << ", \"units\": \""
        << (looks_like_hu(v.min_physical()) ? "HU" : "") << "\", \"depth\": " << d << ", \"position\": [" << p[0]
        << ", " << p[1] << ", " << p[2] << "], \"index\": [";
      for (size_t a = 0; a < 3; ++a) o << (a ? ", " : "") << (p[a] + view.setup().C[a]) / v.spacing[a];
      o << "]";
    }
    o << ", \"frame\": \"LPS, mm from the volume's centre\"}";
    res.set_content(o.str(), "application/json");
  }

  /// The volume's histogram of physical values: `bins` equal bins over its range (docs/viewer.md).
  void histogram(const httplib::Request& q, httplib::Response& res) {
    for (const auto& [name, value] : q.params)
      if (name != "bins") throw Error("unknown parameter '" + name + "'");
    const double bins = q.has_param("bins") ? number(q, "bins") : 256;
    if (bins < 1 || bins > 4096 || bins != std::floor(bins)) throw Error("bins: must be an integer in 1..4096");
    std::call_once(histogram_once_, [&] {
      try {
        raw_histogram_ = renderer_->raw_histogram();
      } catch (const Error&) {  // not bricked, or a part: no histogram (an empty one)
      }
    });
    const VolumeInfo& v = renderer_->info();
    const double lo = v.min_physical(), hi = v.max_physical();
    const size_t n = size_t(bins);
    std::vector<uint64_t> counts(raw_histogram_.empty() ? 0 : n, 0);
    for (size_t i = 0; i < raw_histogram_.size(); ++i) {
      const double x = v.map.physical(int32_t(v.min_raw + i) - v.bias());
      const double t = hi > lo ? (x - lo) / (hi - lo) : 0;
      counts[std::min(n - 1, size_t(std::max(0.0, t * double(n))))] += raw_histogram_[i];
    }
    std::ostringstream o;
    o << std::setprecision(10) << "{\"range\": [" << lo << ", " << hi << "], \"units\": \""
      << (looks_like_hu(lo) ? "HU" : "") << "\", \"counts\": [";
    for (size_t i = 0; i < counts.size(); ++i) o << (i ? ", " : "") << counts[i];
    o << "]}";
    res.set_content(o.str(), "application/json");
  }

  /// A transfer function as the JSON file `--tf` reads: a preset (`tf`) or the request's own (`tf-json`), moved by
  /// `tf-shift` and `tf-scale` (checked, and written back in the command's form).
  void tf_file(const httplib::Request& q, httplib::Response& res) {
    for (const auto& [name, value] : q.params)
      if (name != "tf" && name != "tf-json" && name != "tf-shift" && name != "tf-scale")
        throw Error("unknown parameter '" + name + "'");
    const RenderOptions r = request_options(q, base_, {});
    std::optional<TransferFunction> tf = request_tf(q);
    if (!tf) {
      if (!q.has_param("tf")) throw Error("tf: needs a preset (tf) or a function (tf-json)");
      tf = transfer_function_preset(r.tf);
    }
    const TransferFunction out = moved(*tf, r.tf_shift, r.tf_scale);
    VrtParams p;
    p.tf = out;
    check_vrt_params(p);
    std::string file = out.name.empty() ? "transfer-function" : out.name;
    for (char& ch : file)
      if (!std::isalnum(uint8_t(ch)) && ch != '-' && ch != '_' && ch != '.') ch = '_';
    res.set_header("Content-Disposition", "attachment; filename=\"" + file + ".json\"");
    res.set_header("Cache-Control", "no-store");
    res.set_content(transfer_function_json(out), "application/json");
  }

  void movie(const httplib::Request& q, httplib::Response& res) {
    const RenderOptions r = request_options(q, base_, {"frames", "format", "fps"});
    const std::string format = q.has_param("format") ? q.get_param_value("format") : "webm";
    MovieFormat mf;
    if (!movie_format("x." + format, mf))
      throw Error("format: unknown movie format '" + format + "' (mp4, webm, gif, webp)");
    const int frames = q.has_param("frames") ? int(number(q, "frames")) : 36;
    check_frames(frames, 720);
    const int fps = q.has_param("fps") ? int(number(q, "fps")) : 12;
    check_fps(fps);
    RenderOptions fr = r;
    fr.azimuth = 0;
    view_of(fr);                     // the view's errors before any work
    std::optional<ModeParams> mode;  // the modes beyond the projections (colour for vrt and mida)
    if (!r.projection()) mode = request_mode(q, r);
    // Written (atomically, like every output) into the system's temporary directory and removed once read; a
    // stop by signal removes a movie being written (install_output_cleanup).
    const std::string path =
        (std::filesystem::temp_directory_path() /
         ("mipcast-serve-" + std::to_string(::getpid()) + "-" + std::to_string(counter_++) + "." + format))
            .string();
    struct Remove {
      std::string p;
      ~Remove() { std::filesystem::remove(p); }
    } remove{path};
    {
      MovieWriter writer;
      std::optional<Window> w;
      for (int i = 0; i < frames; ++i) {
        fr.azimuth = 360.0 * i / frames;
        if (mode && mode->colour()) {
          const ModeFrame f = render_mode(*renderer_, view_of(fr), *mode, r);
          if (i == 0) writer.open(path, f.image.width, f.image.height, fps);
          writer.add_frame_rgb(f.rgb);
          continue;
        }
        const Image img =
            mode ? render_mode(*renderer_, view_of(fr), *mode, r).image : renderer_->render(view_of(fr)).image;
        if (!w) w = display_window(r, img, renderer_->info(), false);
        if (i == 0) writer.open(path, img.width, img.height, fps);
        writer.add_frame(window_image(img, *w));
      }
      writer.finish();
    }
    std::ifstream in(path, std::ios::binary);
    std::string body((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    res.set_header("Content-Disposition", "attachment; filename=\"mipcast-rotation." + format + "\"");
    const char* type = mf == MovieFormat::Mp4    ? "video/mp4"
                       : mf == MovieFormat::WebM ? "video/webm"
                       : mf == MovieFormat::Gif  ? "image/gif"
                                                 : "image/webp";
    res.set_content(body, type);
  }

  std::unique_ptr<Renderer> renderer_;
  std::string input_;                   // as clients see it: a name, not a path
  std::set<std::string> server_paths_;  // the input's path as given and resolved
  RenderOptions base_;
  std::mutex mu_;
  std::map<std::string, std::shared_ptr<std::atomic<bool>>> running_;  // each client's render in flight
  std::map<std::string, FramePace> paces_;                             // each HTTP client's frame costs
  std::map<std::pair<int, int>, std::shared_future<std::shared_ptr<const Renderer>>> reduced_;  // (mode, factor)
  std::list<std::pair<std::string, std::shared_ptr<const Image>>> cache_;  // recent images, newest first
  std::atomic<int> counter_{0};
  int ws_port_ = 0;
  std::once_flag histogram_once_;
  std::vector<uint64_t> raw_histogram_;  // Renderer::raw_histogram, made at the first /api/histogram
};

Server::Frame Server::mode_frame(const httplib::Request& q, const RenderOptions& r, const std::atomic<bool>* cancel,
                                 FramePace& pace, int scale, int quality, const std::string& format) {
  const View view = view_of(r, scale);
  ModeParams p = request_mode(q, r);
  const std::string warning = p.warning;
  RenderControl c;
  c.cancel = cancel;
  const bool by_depth = q.get_param_value("display") == "depth";  // dmip, lmip (request_options checks)
  DepthImage depth;
  const ModeFrame res = render_mode(*renderer_, view, p, r, c, by_depth ? &depth : nullptr);
  const Image& img = res.image;
  const auto t0 = std::chrono::steady_clock::now();
  Frame f;
  std::ostringstream win, range;
  if (p.colour()) {
    if (format == "npy")
      f.body = encode_npy_f32(img.height, img.width, 4, res.rgba.rgba);
    else
      f.body = format == "png" ? encode_png_rgb(img.width, img.height, res.rgb)
                               : encode_jpeg(img.width, img.height, res.rgb, quality, true);
  } else if (format == "npy") {
    f.body = by_depth ? encode_npy_f32(depth.height, depth.width, 1, depth.mm) : encode_npy(img);
  } else {
    const Window w = display_window(r, img, renderer_->info(), false);
    win << std::setprecision(10) << w.center << "," << w.width;
    const std::vector<uint8_t> gray = window_image(img, w);
    if (by_depth) {
      double near = 0, far = 0;
      const std::vector<uint8_t> rgb = depth_colored(gray, depth, near, far);
      range << std::setprecision(6) << near << "," << far;
      f.body = format == "png" ? encode_png_rgb(img.width, img.height, rgb)
                               : encode_jpeg(img.width, img.height, rgb, quality, true);
    } else {
      f.body =
          format == "png" ? encode_png(img.width, img.height, gray) : encode_jpeg(img.width, img.height, gray, quality);
    }
  }
  f.type = format == "png" ? "image/png" : format == "jpeg" ? "image/jpeg" : "application/octet-stream";
  std::ostringstream ms1, ms2;
  ms1 << std::fixed << std::setprecision(3) << res.stats.seconds * 1e3;
  const double encode_ms = ms_since(t0);
  ms2 << std::fixed << std::setprecision(3) << encode_ms;
  measured(pace, scale, res.stats.seconds * 1e3 + encode_ms);
  f.headers = {{"X-Render-Ms", ms1.str()}, {"X-Encode-Ms", ms2.str()}, {"X-Scale", std::to_string(scale)}};
  if (format == "jpeg") f.headers.emplace_back("X-Quality", std::to_string(quality));
  if (!win.str().empty()) f.headers.emplace_back("X-Window", win.str());
  if (!range.str().empty()) f.headers.emplace_back("X-Depth-Range", range.str());
  f.headers.emplace_back("X-Image-Size", std::to_string(img.width) + "x" + std::to_string(img.height));
  if (!warning.empty()) f.headers.emplace_back("X-Warning", warning);
  return f;
}

}  // namespace

namespace {

Server& small_server() {
  static Server server(
      std::make_unique<Renderer>(make_phantom({12, 10, 8}), RendererOptions{EngineLevel::Parallel, 4, 2}),
      "phantom:12x10x8", RenderOptions{});
  return server;
}

}  // namespace

std::string answer_message(const std::string& message, bool text) {
  const std::atomic<bool> never{false};
  FramePace pace;
  WsReply r = small_server().answer(message, text, never, pace);
  return r.head.empty() ? "" : r.head + "\n" + r.body;
}

int answer_request(const std::string& target, std::string& body) {
  Server& server = small_server();
  httplib::Request q;
  httplib::Response res;
  const size_t mark = target.find('?');
  const std::string path = target.substr(0, mark);
  if (mark != std::string::npos) httplib::detail::parse_query_text(target.substr(mark + 1), q.params);
  if (path == "/api/movie" && q.has_param("frames") && q.get_param_value("frames").size() > 1) return 0;  // slow
  if (!server.answer(path, q, res)) return 404;
  body = res.body;
  return res.status == -1 ? 200 : res.status;
}

int cmd_serve(const InputOptions& in, const RenderOptions& r, const std::string& bind, int port, int ws_port) {
  if (port < 0 || port > 65535) throw Error("--port: must be in 0..65535");
  if (ws_port < 0 || ws_port > 65535) throw Error("--ws-port: must be in 0..65535");
  // SIGINT and SIGTERM are blocked in every thread (so before any is started) and taken by one that waits for
  // them: before the server listens it ends the process, then it stops the listener cleanly (requests being
  // answered finish first, and nothing is left behind).
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  httplib::Server svr;
  std::atomic<bool> listening{false}, done{false};
  std::thread stopper([&] {
    int sig = 0;
    sigwait(&stop_signals, &sig);
    if (done) return;
    if (!listening) std::_Exit(128 + sig);
    while (!svr.is_running() && !done) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    svr.stop();
  });
  struct Join {
    std::thread& t;
    std::atomic<bool>& done;
    ~Join() {
      done = true;
      pthread_kill(t.native_handle(), SIGTERM);  // wakes the waiting thread if the server stopped otherwise
      t.join();
    }
  } join{stopper, done};

  const RendererOptions eo = engine_options(r, in);
  double load_s = 0;
  auto renderer = open_renderer(
      in, eo, [](const VolumeInfo&) {}, load_s);
  Server server(std::move(renderer), in.inputs.front(), r);
  if (r.projection()) server.prepare_moving_frames(view_params(r).mode);
  server.routes(svr);
  svr.new_task_queue = [] { return new BoundedQueue; };
  // On loopback, only requests naming this machine: a page of another site that rebinds its name to 127.0.0.1
  // could otherwise read the volume's images.
  svr.set_pre_routing_handler([bind](const httplib::Request& q, httplib::Response& res) {
    if (host_allowed(q.get_header_value("Host"), bind)) return httplib::Server::HandlerResponse::Unhandled;
    res.status = 403;
    res.set_content("unknown host\n", "text/plain");
    return httplib::Server::HandlerResponse::Handled;
  });
  svr.set_payload_max_length(1 << 16);
  svr.set_read_timeout(10, 0);
  svr.set_keep_alive_timeout(5);
  // A response goes out in several writes (headers, body): without TCP_NODELAY, Nagle's algorithm holds the last
  // one back until the client's delayed acknowledgement of the first.
  svr.set_tcp_nodelay(true);
  const int bound = port == 0 ? svr.bind_to_any_port(bind) : (svr.bind_to_port(bind, port) ? port : -1);
  if (bound < 0) throw Error("--port: cannot listen on " + bind + ":" + std::to_string(port));
  if (!loopback_address(bind))
    std::cerr << "mipcast: warning: serving on " << bind << ": the volume can be viewed from the network\n";
  // Frames also travel as WebSocket messages, on a port of their own (cpp-httplib has no WebSocket support).
  WsServer ws(server, bind, ws_port, bound);
  server.set_ws_port(ws.port());
  const std::string host = bind.find(':') != std::string::npos ? "[" + bind + "]" : bind;
  std::cout << "mipcast serve: http://" << host << ":" << bound << "/\n"
            << "mipcast serve: frames on ws://" << host << ":" << ws.port() << "/ws" << std::endl;
  listening = true;
  ws.start();
  svr.listen_after_bind();
  ws.stop();
  chatter() << "mipcast serve: stopped\n";
  return 0;
}

}  // namespace mipcast::cli
