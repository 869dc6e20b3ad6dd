#include "commands.hpp"

#include <tbb/info.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <exception>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <memory>
#include <mutex>
#include <numeric>
#include <sstream>
#include <thread>
#include <vector>

#include "compare.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/movie.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "mipcast/window.hpp"
#include "modes.hpp"
#include "mpi.hpp"
#include "progress.hpp"
#include "serve.hpp"

namespace fs = std::filesystem;

namespace mipcast::cli {

namespace {

std::vector<int> parse_block_sizes(const std::string& list) {
  std::vector<int> sizes;
  if (list.empty()) return sizes;
  for (const auto& s : split(list, ',')) {
    const int b = int(parse_integer("--block-sizes", s));
    try {
      check_block_edge(b);
    } catch (const Error& e) {
      throw Error("--block-sizes", "each " + e.detail());
    }
    sizes.push_back(b);
  }
  return sizes;
}

/// One variant of bench --modes: MODE[+slab=MM][+noskip] for the projections, vrt[=PRESET][+noshade],
/// dmip[=STRENGTH], lmip[=THRESHOLD] or mida[=PRESET][+gamma=G] (each with +slab=MM).
struct Variant {
  std::string name;
  Mode mode = Mode::Mip;
  std::string other;  // vrt, dmip, lmip, mida (empty: a projection)
  std::string arg;    // what follows '=': vrt, mida: a preset; dmip: the strength; lmip: the threshold
  bool shading = true;
  std::optional<double> gamma;
  double slab = 0;
  bool noskip = false;
  std::optional<double> elevation;  // bench --elevations: this elevation instead of the view's
};

/// bench --elevations E1,E2,...: one variant per elevation, in the view's mode.
std::vector<Variant> parse_elevations(const std::string& list, Mode mode) {
  std::vector<Variant> out;
  if (list.empty()) return out;
  for (const auto& item : split(list, ',')) {
    Variant v;
    v.mode = mode;
    v.elevation = parse_number("--elevations", item);
    if (std::abs(*v.elevation) > 90) throw Error("--elevations: each must be in -90..90, got '" + item + "'");
    v.name = "elevation " + item;
    out.push_back(v);
  }
  return out;
}

std::vector<Variant> parse_variants(const std::string& list) {
  std::vector<Variant> out;
  if (list.empty()) return out;
  for (const auto& item : split(list, ',')) {
    Variant v;
    v.name = item;
    const auto parts = split(item, '+');
    const size_t eq = parts[0].find('=');
    const std::string head = parts[0].substr(0, eq);
    if (head == "vrt" || head == "dmip" || head == "lmip" || head == "mida") {
      v.other = head;
      if (eq != std::string::npos) v.arg = parts[0].substr(eq + 1);
      if ((head == "vrt" || head == "mida") && eq != std::string::npos) transfer_function_preset(v.arg);
      if (head == "dmip" && eq != std::string::npos) parse_number("--modes", v.arg);
      if (head == "lmip" && eq != std::string::npos) parse_number("--modes", v.arg);
    } else {
      try {
        v.mode = parse_mode(parts[0]);
      } catch (const Error&) {
        throw Error("--modes: unknown mode '" + parts[0] + "' in '" + item +
                    "' (mip, minip, aip, vrt[=PRESET], dmip[=STRENGTH], lmip[=THRESHOLD], mida[=PRESET])");
      }
    }
    for (size_t i = 1; i < parts.size(); ++i) {
      if (v.other == "vrt" && parts[i] == "noshade") {
        v.shading = false;
      } else if (parts[i] == "noskip" && v.other.empty()) {
        v.noskip = true;
      } else if (v.other == "mida" && parts[i].rfind("gamma=", 0) == 0) {
        v.gamma = parse_number("--modes", parts[i].substr(6));
      } else if (parts[i].rfind("slab=", 0) == 0) {
        v.slab = parse_number("--modes", parts[i].substr(5));
        if (!(v.slab > 0) || v.slab > 1e7) throw Error("--modes: slab thickness must be in (0, 1e7] mm");
      } else {
        throw Error("--modes: unknown option '" + parts[i] + "' in '" + item +
                    "' (slab=MM, noskip; vrt: noshade; mida: gamma=G)");
      }
    }
    out.push_back(v);
  }
  return out;
}

}  // namespace

namespace {

void write_display(const std::string& path, const Image& img, const RenderOptions& r, const VolumeInfo& vol) {
  write_png(path, img.width, img.height, window_image(img, display_window(r, img, vol)));
}

void check_values_name(const std::string& path) {
  const std::string ext = fs::path(path).extension().string();
  if (ext != ".npy" && ext != ".nrrd") throw Error(path + ": --values needs a .npy or .nrrd file name");
}

void write_values(const std::string& path, const Image& img) {
  check_values_name(path);
  if (fs::path(path).extension() == ".npy")
    write_npy(path, img);
  else
    write_nrrd(path, img);
}

double median_of(std::vector<double> v) {
  Timing t;
  t.t = std::move(v);
  return t.median();
}

/// This process's peak resident set (VmHWM), in MB; a reader child's memory is not included.
double peak_rss_mb() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) * 1024 / 1e6;
  return 0;
}

}  // namespace

namespace {

/// Frame i of a full turn about z in `frames` steps (azimuth 360 i / frames), the rest of the view from p.
View rotation_view(const Renderer& e, ViewParams p, int i, int frames) {
  p.azimuth = 360.0 * i / frames;
  return e.view(p);
}

/// What `rotate -o` names: a movie by its extension (.mp4, .webm, .gif, .webp), or a directory of PNG frames
/// (a name ending in '/', an existing directory, or a name with no extension). Throws for other extensions.
bool rotate_output_is_movie(const std::string& out) {
  MovieFormat f;
  if (movie_format(out, f)) return true;
  std::error_code ec;
  if (out.empty() || out.back() == '/' || fs::is_directory(out, ec)) return false;
  const std::string ext = fs::path(out).extension().string();
  if (!ext.empty())
    throw Error(out + ": unknown movie format '" + ext +
                "' (use .mp4, .webm, .gif or .webp, or a directory of PNG frames: DIR or DIR/)");
  return false;
}

/// Encodes frames on a worker thread while the next ones render. At most `capacity` rendered frames wait
/// in the queue (push blocks while it is full), so memory stays bounded. The worker's first error stops it;
/// push and finish rethrow it on the rendering thread.
/// A frame of a rotation: the projection's image, or (volume rendering) its RGB pixels with the image's size.
struct RotationFrame {
  Image image;
  std::vector<uint8_t> rgb;
};

class EncodeQueue {
 public:
  using Encode = std::function<void(const RotationFrame&, int index)>;
  EncodeQueue(Encode encode, size_t capacity) : encode_(std::move(encode)), capacity_(capacity) {
    worker_ = std::thread([this] { work(); });
  }
  /// Without finish() (an error on the rendering thread): drops the waiting frames and stops the worker.
  ~EncodeQueue() {
    {
      const std::lock_guard lock(mu_);
      closed_ = abandon_ = true;
    }
    ready_.notify_all();
    if (worker_.joinable()) worker_.join();
  }
  EncodeQueue(const EncodeQueue&) = delete;
  EncodeQueue& operator=(const EncodeQueue&) = delete;

  void push(RotationFrame img, int index) {
    std::unique_lock lock(mu_);
    room_.wait(lock, [&] { return queue_.size() < capacity_ || error_; });
    if (error_) std::rethrow_exception(error_);
    queue_.emplace_back(std::move(img), index);
    lock.unlock();
    ready_.notify_one();
  }
  /// Waits until every frame is encoded.
  void finish() {
    {
      const std::lock_guard lock(mu_);
      closed_ = true;
    }
    ready_.notify_all();
    worker_.join();
    if (error_) std::rethrow_exception(error_);
  }
  /// Seconds the worker spent encoding.
  double busy_seconds() const { return busy_; }

 private:
  void work() {
    for (;;) {
      std::unique_lock lock(mu_);
      ready_.wait(lock, [&] { return !queue_.empty() || closed_; });
      if (abandon_ || queue_.empty()) return;
      std::pair<RotationFrame, int> item = std::move(queue_.front());
      queue_.pop_front();
      lock.unlock();
      room_.notify_one();
      const auto t0 = std::chrono::steady_clock::now();
      try {
        encode_(item.first, item.second);
      } catch (...) {
        lock.lock();
        error_ = std::current_exception();
        lock.unlock();
        room_.notify_all();
        return;
      }
      busy_ += seconds_since(t0);
    }
  }

  Encode encode_;
  size_t capacity_;
  std::mutex mu_;
  std::condition_variable ready_, room_;
  std::deque<std::pair<RotationFrame, int>> queue_;
  bool closed_ = false, abandon_ = false;
  std::exception_ptr error_;
  double busy_ = 0;  // written by the worker, read after join
  std::thread worker_;
};

/// Rendered frames wait for the encoder in a queue of this many (each is width * height * 2 bytes).
constexpr size_t kEncodeQueue = 3;
/// zlib level of rotate's PNG frames: at the default (6) a 512x512 frame took longer to write than to render.
constexpr int kFramePngLevel = 3;

/// A full turn about z into `out` (a movie or a directory of PNGs). Frames are encoded on a worker thread
/// while the next renders. `start` is when the command started and `load_s` the time the volume took to load,
/// for the total wall time.
int rotate(const InputOptions& in, const RenderOptions& r, int frames, const std::string& out, int fps, bool mpi,
           std::chrono::steady_clock::time_point start) {
  const bool movie = rotate_output_is_movie(out);
  const ViewParams p = view_params(r);
  if (movie) check_output_dir(out);
  double load_s = 0, volume_mb = 0;
  const auto scene = open_scene(
      in, engine_options(r, in), mpi,
      [&](const VolumeInfo& v) {
        warn_preset(r, in.inputs.front(), v);
        make_view(v.dims, v.spacing, p);  // the view's errors before anything is written
        volume_mb = double(v.dims[0]) * double(v.dims[1]) * double(v.dims[2]) * 2 / 1e6;
      },
      load_s, r.vrt());
  const Renderer* engine = &scene->renderer();
  const bool root = scene->root();
  // A run that fails after frames were written (e.g. its input changed while mapped) removes them again, and the
  // directory when it made it: a failed command leaves no output.
  struct Frames {
    std::string dir;
    bool made_dir = false, keep = false;
    std::vector<std::string> written;  // by the encoding worker, read once it is joined
    ~Frames() {
      if (keep) return;
      std::error_code ec;
      for (const std::string& f : written) fs::remove(f, ec);
      if (made_dir) fs::remove(dir, ec);  // only when empty
    }
  } frames_written;
  if (!movie && root) {
    std::error_code ec;
    frames_written.dir = out;
    frames_written.made_dir = fs::create_directories(out, ec);
    if (!fs::is_directory(out)) throw Error(out + ": cannot create output directory");
  }
  std::optional<Window> window;
  MovieWriter writer;  // used by the worker only, until finish()
  // On the worker thread, in frame order.
  auto encode = [&](const RotationFrame& f, int i) {
    const Image& img = f.image;
    const bool colour = !f.rgb.empty();
    std::vector<uint8_t> gray;
    if (!colour) {
      // One window for the whole movie, from the first frame unless given.
      if (!window) window = display_window(r, img, engine->info());
      gray = window_image(img, *window);
    }
    if (movie) {
      if (i == 0) writer.open(out, img.width, img.height, fps);
      if (colour)
        writer.add_frame_rgb(f.rgb);
      else
        writer.add_frame(gray);
    } else {
      std::ostringstream name;
      name << "frame_" << std::setw(4) << std::setfill('0') << i << ".png";
      const std::string path = (fs::path(out) / name.str()).string();
      if (colour)
        write_png_rgb(path, img.width, img.height, f.rgb, kFramePngLevel);
      else
        write_png(path, img.width, img.height, gray, kFramePngLevel);
      frames_written.written.push_back(path);
    }
  };
  std::optional<ModeParams> mode;
  if (!r.projection()) {
    mode = mode_params(r, engine->info());
    if (!mode->warning.empty() && root) std::cerr << "mipcast: warning: " << mode->warning << "\n";
  }
  Timing t;
  ProgressBar bar("rotate");
  EncodeQueue queue(encode, kEncodeQueue);
  for (int i = 0; i < frames; ++i) {
    const View view = rotation_view(*engine, p, i, frames);
    const auto t0 = std::chrono::steady_clock::now();
    RotationFrame f;
    if (mode && mode->mode == "vrt") {  // through the scene: --mpi composites the ranks' parts
      const ColorResult res = scene->render_vrt(view, mode->vrt);
      t.vrt = true;
      t.add(seconds_since(t0), Path::Auto);
      f.image.width = res.image.width;
      f.image.height = res.image.height;
      f.rgb = res.image.rgb8(mode->vrt.background);
    } else if (mode) {
      ModeFrame m = render_mode(*engine, view, *mode, r);
      t.vrt = true;
      t.add(seconds_since(t0), Path::Auto);
      f.image = std::move(m.image);
      f.rgb = std::move(m.rgb);
    } else {
      RenderResult res = scene->render(view);
      t.add(seconds_since(t0), res.stats.path);
      f.image = std::move(res.image);
    }
    if (root) queue.push(std::move(f), i);
    bar.update(double(i + 1) / frames, std::to_string(i + 1) + "/" + std::to_string(frames));
  }
  queue.finish();
  frames_written.keep = true;
  if (!root) return 0;
  if (movie) writer.finish();
  bar.done();
  const double wall = seconds_since(start), render = std::accumulate(t.t.begin(), t.t.end(), 0.0);
  std::cout << std::fixed << std::setprecision(2) << frames << " frames written to " << out;
  if (movie) std::cout << " (" << writer.encoder() << ", " << fps << " frames/s)";
  std::cout << "; render time per frame: min " << t.min() * 1e3 << " ms, median " << t.median() * 1e3 << " ms, avg "
            << t.avg() * 1e3 << " ms, max " << t.max() * 1e3 << " ms (" << 1 / t.avg() << " frames/s)\n";
  const double sum = load_s + engine->bricking_seconds() + render;
  std::cout << std::setprecision(3) << "total wall time " << wall << " s = " << std::setprecision(2) << wall / sum
            << "x the sum of load " << std::setprecision(3) << load_s << " s, bricking " << engine->bricking_seconds()
            << " s and render " << render << " s; encoding took " << queue.busy_seconds()
            << " s on a worker thread beside rendering\n";
  chatter() << "peak memory of this process: " << peak_rss_mb() << " MB (volume " << volume_mb << " MB)\n";
  return 0;
}

}  // namespace

void check_options(const Invocation& inv) {
  const RenderOptions& r = inv.r;
  if (inv.command == "tf") {
    if (!inv.r.tf.empty()) transfer_function_preset(inv.r.tf);
    if (!inv.r.output.empty() && fs::path(inv.r.output).extension() != ".json")
      throw Error("-o: " + inv.r.output + ": transfer functions are written as .json");
    return;
  }
  if (inv.command != "demo") inv.in.to_load_options();
  if (inv.in.inputs.size() == 1 && fs::path(inv.in.inputs.front()).extension() == ".mipc") {
    const std::pair<const std::string*, const char*> given[] = {{&inv.in.raw_dims, "--raw-dims"},
                                                                {&inv.in.raw_type, "--raw-type"},
                                                                {&inv.in.spacing, "--spacing"},
                                                                {&inv.in.series, "--series"}};
    for (const auto& [value, flag] : given)
      if (!value->empty()) throw Error(std::string(flag) + ": not with a brick file (it keeps what it was made with)");
  }
  if (inv.command == "info") return;
  view_mode(r);
  const bool mida = r.mode == "mida";
  if ((r.vrt() || (mida && !r.tf.empty())) && (!r.window.empty() || !r.preset.empty()))
    throw Error(std::string(r.window.empty() ? "--preset" : "--window") + ": not with --mode " + r.mode +
                " and a transfer function (it gives the colours)");
  if (!r.colour() && inv.command != "bench" &&
      (!r.tf.empty() || r.tf_shift != 0 || r.tf_scale != 1 || r.shading != "on" || !r.background.empty()))
    throw Error("--tf, --tf-shift, --tf-scale, --shading and --background are for --mode vrt (and mida)");
  if (mida && r.shading != "on") throw Error("--shading: mida shades nothing");
  if (mida && r.tf.empty() && (r.tf_shift != 0 || r.tf_scale != 1))
    throw Error("--tf-shift, --tf-scale: mida moves a transfer function given by --tf");
  if (r.depth_cue != 0.5 && r.mode != "dmip") throw Error("--depth-cue: for --mode dmip");
  if (!r.threshold.empty() && r.mode != "lmip") throw Error("--threshold: for --mode lmip");
  if (r.mida_gamma != 0 && !mida) throw Error("--mida-gamma: for --mode mida");
  if (!r.threshold.empty()) parse_number("threshold", r.threshold);
  DmipParams dmip;
  dmip.strength = r.depth_cue;
  check_dmip_params(dmip);
  if (!(r.mida_gamma >= -1 && r.mida_gamma <= 1)) throw Error("mida gamma", "must be in -1..1");
  if (inv.mpi && !r.projection() && !r.vrt())
    throw Error("--mpi: --mode " + r.mode + " needs each ray's samples in order, in one process");
  if (inv.command == "export") {
    if (fs::path(r.output).extension() != ".nrrd") throw Error(r.output + ": export writes .nrrd files");
    return;
  }
  if (inv.command == "brick") {
    if (fs::path(r.output).extension() != ".mipc") throw Error(r.output + ": brick writes .mipc files");
    engine_options(r, inv.in);
    return;
  }
  engine_options(r, inv.in);
  if (inv.command == "demo") {
    check_frames(inv.frames, 100000);
    return;
  }
  if (inv.command == "serve") {
    if (inv.port < 0 || inv.port > 65535) throw Error("--port: must be in 0..65535");
    if (inv.ws_port < 0 || inv.ws_port > 65535) throw Error("--ws-port: must be in 0..65535");
    return;
  }
  check_view_params(view_params(r));
  if (!r.preset.empty() && !r.window.empty()) throw Error("--preset and --window are mutually exclusive");
  if (!r.preset.empty()) window_preset(r.preset);
  if (!r.window.empty()) {
    double c, w;
    parse_window(r.window, c, w);
  }
  if (inv.command == "compare") {
    if (!r.projection() && !r.vrt())
      throw Error("compare: --mode " + r.mode + " is not offered (mip, minip, aip, vrt: docs/quality.md)");
    std::string ext = fs::path(r.output).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext != ".png") throw Error(r.output + ": compare writes its report as a .png picture");
    parse_against(inv.against);
    if (inv.truth_oversample < 1 || inv.truth_oversample > kMaxOversample)
      throw Error("--truth-oversample: must be in 1.." + std::to_string(kMaxOversample));
  } else if (inv.command == "render") {
    if (r.output.empty()) throw Error("render: -o OUT.png is required");
    if (!r.values.empty()) check_values_name(r.values);
    if (!r.depth.empty()) {
      if (!(r.depth.size() > 4 && r.depth.ends_with(".npy"))) throw Error("--depth: writes a .npy file");
      if (r.vrt() || r.mode == "aip")
        throw Error("--depth: for mip, minip, dmip, lmip and mida (the sample that gave a pixel; " + r.mode +
                    " has none of its own)");
      if (inv.mpi) throw Error("--depth: not with --mpi");
    }
  } else if (inv.command == "rotate") {
    check_frames(inv.frames, 100000);
    check_fps(inv.fps);
    rotate_output_is_movie(inv.dir);
  } else if (inv.command == "bench") {
    check_frames(inv.frames, 10000);
    if (inv.repeats < 1 || inv.repeats > 1000) throw Error("--repeats: must be in 1..1000");
    parse_block_sizes(inv.block_sizes);
    parse_variants(inv.modes);
    parse_elevations(inv.elevations, Mode::Mip);
    if (!inv.modes.empty() + !inv.elevations.empty() + !inv.block_sizes.empty() > 1)
      throw Error("bench: --modes, --elevations and --block-sizes exclude each other");
    if (inv.mpi && inv.r.vrt()) throw Error("bench --mpi: times projections; --mode vrt is not offered with it");
    if (inv.mpi && !(inv.modes.empty() && inv.elevations.empty() && inv.block_sizes.empty()))
      throw Error("bench --mpi: times one rotation; --modes, --elevations and --block-sizes are not offered with it");
  }
}

int cmd_brick(const InputOptions& in, const RenderOptions& r) {
  check_output_dir(r.output);
  const RendererOptions o = engine_options(r, in);
  BrickedInput b;
  {
    ProgressBar bar("bricking into " + r.output);
    b = brick_input_to_file(in.inputs, in.to_load_options(), o.block, r.output, "source: " + in.inputs.front(),
                            [&](double f) { bar.update(f); });
  }
  print_warnings(in, b.load);
  const auto& d = b.volume.dims;
  chatter() << "bricked " << in.inputs.front() << " (" << d[0] << "x" << d[1] << "x" << d[2] << ", " << o.block
            << "^3 blocks, " << (b.streamed ? "layer by layer" : "loaded whole") << ") in " << std::fixed
            << std::setprecision(2) << b.seconds << " s\n";
  std::cout << "wrote " << r.output << "\n";
  return 0;
}

int run_command(Invocation& inv) {
  check_options(inv);
  if (inv.command == "info") return cmd_info(inv.in);
  if (inv.command == "tf") return cmd_tf(inv.r.tf, inv.r.output);
  if (inv.command == "render") return cmd_render(inv.in, inv.r, inv.mpi);
  if (inv.command == "rotate") return cmd_rotate(inv.in, inv.r, inv.frames, inv.dir, inv.fps, inv.mpi);
  if (inv.command == "bench" && inv.mpi) return cmd_bench_mpi(inv.in, inv.r, inv.frames, inv.json);
  if (inv.command == "bench")
    return cmd_bench(inv.in, inv.r, inv.frames, inv.repeats, inv.json, inv.block_sizes, inv.csv, inv.modes,
                     inv.elevations);
  if (inv.command == "compare") return cmd_compare(inv.in, inv.r, inv.against, inv.truth_oversample, inv.json);
  if (inv.command == "demo") return cmd_demo(inv.dir, inv.frames, inv.r);
  if (inv.command == "serve") return cmd_serve(inv.in, inv.r, inv.bind, inv.port, inv.ws_port);
  if (inv.command == "brick") return cmd_brick(inv.in, inv.r);
  if (inv.command == "export") {
    check_output_dir(inv.r.output);
    const Loaded l = load(inv.in);
    write_nrrd_volume(inv.r.output, l.volume);
    std::cout << "wrote " << inv.r.output << "\n";
    return 0;
  }
  throw Error("unknown command '" + inv.command + "'");
}

int cmd_info(const InputOptions& in) {
  const Loaded l = load(in);
  const Volume& v = l.volume;
  const LoadInfo& i = l.info;
  static const char* axis_names[3][2] = {{"L", "R"}, {"P", "A"}, {"S", "I"}};
  std::cout << std::setprecision(6);
  std::cout << "input:       " << in.inputs.front() << (in.inputs.size() > 1 ? " (and more slice files)" : "") << "\n";
  std::cout << "format:      " << i.format << "\n";
  if (!i.series_uid.empty())
    std::cout << "series:      " << i.series_uid << " (" << i.slice_count << " slices; " << i.series_count
              << " series in directory)\n";
  std::cout << "stored type: " << i.stored_type << "\n";
  std::cout << "as read:     dims " << i.dims_as_read[0] << "x" << i.dims_as_read[1] << "x" << i.dims_as_read[2]
            << ", spacing " << i.spacing_as_read[0] << " / " << i.spacing_as_read[1] << " / " << i.spacing_as_read[2]
            << " mm\n";
  if (i.has_orientation) {
    std::cout << "direction:   (LPS, columns = file axes)\n";
    for (int r = 0; r < 3; ++r)
      std::cout << "             " << std::setw(10) << i.direction[r][0] << " " << std::setw(10) << i.direction[r][1]
                << " " << std::setw(10) << i.direction[r][2] << "\n";
    std::cout << "canonical:   ";
    for (int a = 0; a < 3; ++a) {
      const int c = i.axis_to_canonical[a];
      std::cout << "file axis " << a << " -> "
                << "ijk"[c] << " (toward " << axis_names[c][0] << ")" << (i.flipped[a] ? " flipped" : "")
                << (a < 2 ? "; " : "\n");
    }
    std::cout << "obliquity:   " << i.obliquity_deg << " deg\n";
  } else {
    std::cout << "orientation: none in the file; axes taken as they are\n";
  }
  std::cout << "volume:      dims " << v.dims[0] << "x" << v.dims[1] << "x" << v.dims[2] << ", spacing " << v.spacing[0]
            << " / " << v.spacing[1] << " / " << v.spacing[2] << " mm, " << type_name(v.type) << "\n";
  std::cout << "values:      " << v.map.physical(v.value(v.min_raw)) << " .. " << v.map.physical(v.value(v.max_raw))
            << (v.map.exact ? " (exact)" : " (mapped linearly to 16 bits)") << "\n";
  if (!v.map.exact) std::cout << "mapping:     physical = value * " << v.map.slope << " + " << v.map.intercept << "\n";
  std::cout << "SIMD:        " << simd_targets().front() << " (supported:";
  for (const auto& t : simd_targets()) std::cout << " " << t;
  std::cout << ")\n";
  std::cout << "vrt presets: ";  // --mode vrt --tf NAME (docs/vrt.md); those that do not suit this volume marked
  const VolumeInfo vi = volume_info(v);
  for (const std::string& n : transfer_function_presets()) {
    const TransferFunction tf = transfer_function_preset(n);
    std::cout << (n == transfer_function_presets().front() ? "" : ", ") << n
              << (transfer_function_warning(tf, vi).empty() ? "" : " (for HU: not this volume)");
  }
  std::cout << "\n";
  if (!i.description.empty()) {
    std::cout << "saved with:\n";
    std::istringstream lines(i.description);
    for (std::string line; std::getline(lines, line);) std::cout << "  " << line << "\n";
  }
  std::cout << "warnings:    " << i.warnings.size() << "\n";
  for (const auto& w : i.warnings) std::cout << "  - " << w << "\n";
  return 0;
}

namespace {

/// One process's renderer as a scene.
class LocalScene : public Scene {
 public:
  explicit LocalScene(std::unique_ptr<Renderer> r) : r_(std::move(r)) {}
  const Renderer& renderer() const override { return *r_; }
  RenderResult render(const View& v) override { return r_->render(v); }
  ColorResult render_vrt(const View& v, const VrtParams& p) override { return r_->render_vrt(v, p); }

 private:
  std::unique_ptr<Renderer> r_;
};

}  // namespace

std::unique_ptr<Scene> open_scene(const InputOptions& in, const RendererOptions& o, bool mpi,
                                  const std::function<void(const VolumeInfo&)>& check, double& load_s, bool vrt) {
  if (mpi) return open_distributed_scene(in, o, check, load_s, vrt);
  auto r = open_renderer(in, o, check, load_s);
  return std::make_unique<LocalScene>(std::move(r));
}

int cmd_tf(const std::string& name, const std::string& output) {
  if (name.empty()) {
    for (const std::string& n : transfer_function_presets()) {
      const TransferFunction tf = transfer_function_preset(n);
      size_t i = 0;
      while (i + 1 < tf.opacity.size() && tf.opacity[i + 1].y == 0) ++i;
      std::cout << std::left << std::setw(12) << n << std::right << (tf.units.empty() ? "any units" : tf.units)
                << ", opaque above " << tf.opacity[i].value << "\n";
    }
    return 0;
  }
  const std::string json = transfer_function_json(transfer_function_preset(name));
  if (output.empty())
    std::cout << json;
  else
    write_file_atomic(output, json);
  return 0;
}

int cmd_render(const InputOptions& in, const RenderOptions& r, bool mpi) {
  check_output_dir(r.output);
  if (r.colour() && !r.values.empty() && !(r.values.size() > 4 && r.values.ends_with(".npy")))
    throw Error("--values: " + r.mode + " writes its RGBA values as .npy");
  if (!r.values.empty()) check_output_dir(r.values);
  if (!r.depth.empty()) check_output_dir(r.depth);
  ViewParams p = view_params(r, true);
  const RendererOptions eo = engine_options(r, in);
  double load_s = 0;
  const auto scene = open_scene(
      in, eo, mpi, [&](const VolumeInfo& v) { make_view(v.dims, v.spacing, p); }, load_s,
      r.vrt());  // view errors before bricking
  const Renderer* engine = &scene->renderer();
  const View view = engine->view(p);
  if (r.vrt()) {
    ModeParams mp = mode_params(r, engine->info());
    if (!mp.warning.empty() && scene->root()) std::cerr << "mipcast: warning: " << mp.warning << "\n";
    const ColorResult res = scene->render_vrt(view, mp.vrt);
    if (!scene->root()) return 0;
    const ColorImage& img = res.image;
    chatter() << "rendered " << img.width << "x" << img.height << " (" << mp.label() << ") in " << std::fixed
              << std::setprecision(2) << res.stats.seconds * 1e3 << " ms (" << res.stats.samples << " samples, "
              << res.stats.blocks_cast << " blocks cast, " << res.stats.blocks_skipped << " skipped)\n";
    write_png_rgb(r.output, img.width, img.height, img.rgb8(mp.vrt.background));
    if (!r.values.empty()) write_file_atomic(r.values, encode_npy_f32(img.height, img.width, 4, img.rgba));
    return 0;
  }
  if (!r.projection()) {
    ModeParams mp = mode_params(r, engine->info());
    if (!mp.warning.empty()) std::cerr << "mipcast: warning: " << mp.warning << "\n";
    DepthImage depth;
    const ModeFrame f = render_mode(*engine, view, mp, r, {}, r.depth.empty() ? nullptr : &depth);
    chatter() << "rendered " << f.image.width << "x" << f.image.height << " (" << mp.label() << ") in " << std::fixed
              << std::setprecision(2) << f.stats.seconds * 1e3 << " ms (" << f.stats.samples << " samples, "
              << f.stats.blocks_cast << " blocks cast, " << f.stats.blocks_skipped << " skipped)\n";
    if (mp.colour()) {
      write_png_rgb(r.output, f.image.width, f.image.height, f.rgb);
      if (!r.values.empty()) write_file_atomic(r.values, encode_npy_f32(f.rgba.height, f.rgba.width, 4, f.rgba.rgba));
    } else {
      write_display(r.output, f.image, r, engine->info());
      if (!r.values.empty()) write_values(r.values, f.image);
    }
    if (!r.depth.empty()) write_file_atomic(r.depth, encode_npy_f32(depth.height, depth.width, 1, depth.mm));
    return 0;
  }
  const RenderResult res = scene->render(view);
  if (!scene->root()) return 0;
  const Image& img = res.image;
  chatter() << "rendered " << img.width << "x" << img.height << " in " << std::fixed << std::setprecision(2)
            << res.stats.seconds * 1e3 << " ms (" << res.stats.samples << " samples, " << res.stats.blocks_cast
            << " blocks cast, " << res.stats.blocks_skipped << " skipped)\n";
  warn_preset(r, in.inputs.front(), engine->info());
  write_display(r.output, img, r, engine->info());
  if (!r.values.empty()) write_values(r.values, img);
  if (!r.depth.empty()) {
    const auto t0 = std::chrono::steady_clock::now();
    const DepthImage d = engine->depth(view, img);
    chatter() << "depth in " << std::fixed << std::setprecision(2) << seconds_since(t0) * 1e3 << " ms\n";
    write_file_atomic(r.depth, encode_npy_f32(d.height, d.width, 1, d.mm));
  }
  return 0;
}

int cmd_rotate(const InputOptions& in, const RenderOptions& r, int frames, const std::string& out, int fps, bool mpi) {
  return rotate(in, r, frames, out, fps, mpi, std::chrono::steady_clock::now());
}

int cmd_demo(const std::string& dir, int frames, const RenderOptions& engine) {
  InputOptions in;
  in.inputs = {"phantom:256"};
  RenderOptions r = engine;
  r.elevation = 20;
  if (!quiet()) std::cout << "mipcast demo: rotating the built-in CT angiography phantom (phantom:256)\n";
  return rotate(in, r, frames, dir, 12, false, std::chrono::steady_clock::now());
}

}  // namespace mipcast::cli

namespace mipcast::cli {

namespace {

struct LevelResult {
  std::string name;
  Timing t;
};

Timing time_rotation(const Renderer& e, const ViewParams& p, int frames, const std::string& label) {
  Timing t;
  ProgressBar bar(label);
  for (int i = 0; i < frames; ++i) {
    const View view = rotation_view(e, p, i, frames);
    const auto t0 = std::chrono::steady_clock::now();
    const RenderResult img = e.render(view);
    t.add(seconds_since(t0), img.stats.path);
    bar.update(double(i + 1) / frames, std::to_string(i + 1) + "/" + std::to_string(frames));
  }
  return t;
}

/// A JSON array of numbers: [a, b, ...].
std::string json_array(const std::vector<double>& v) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(3) << "[";
  for (size_t i = 0; i < v.size(); ++i) o << (i ? ", " : "") << v[i];
  o << "]";
  return o.str();
}

struct ThreadScaling {
  std::vector<double> ms1, msn, ratios, independent;
  std::vector<double> probe_before, probe_after;  // core_probe around each repetition
  std::vector<double> quiet_ratios;               // the ratios of repetitions with n free cores before and after
};

/// How much longer n threads of pure arithmetic take at once than one alone: 1.0 when n cores are free, about
/// 2 when only one of two is. Measures the machine, not mipcast (no memory traffic).
double core_probe(int n) {
  static std::atomic<uint64_t> sink{0};
  const auto spin = [] {
    uint64_t x = 1;
    for (int i = 0; i < 3000000; ++i) x = x * 6364136223846793005ULL + 1442695040888963407ULL;
    sink += x;
  };
  auto t0 = std::chrono::steady_clock::now();
  spin();
  const double one = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  std::vector<std::thread> pool;
  for (int w = 0; w < n; ++w) pool.emplace_back(spin);
  for (auto& t : pool) t.join();
  return seconds_since(t0) / one;
}

constexpr double kQuietProbe = 1.15;  // a repetition is quiet when core_probe is at most this before and after

/// Thread scaling, repeated (the machine's second core comes and goes). Each repetition renders the rotation
/// at 1 and at n threads on one engine, frame by frame in alternating order, so both see the same phase of
/// the machine and the same caches. It also times n threads each rendering a share of the frames with one
/// worker, at once: what n cores give with no parallel overhead at all, the bound for the scaling. A probe before
/// and after each repetition says whether n cores were free (the quiet repetitions).
ThreadScaling thread_scaling(const Volume& vol, const RendererOptions& base, const ViewParams& p, int frames, int n,
                             int repeats) {
  RendererOptions o = base;
  o.level = EngineLevel::Parallel;
  o.threads = n;
  const Renderer e(vol, with_bricking_progress(o, "bricking (thread scaling)"));
  std::vector<View> views;
  for (int i = 0; i < frames; ++i) views.push_back(rotation_view(e, p, i, frames));
  auto timed = [&](const View& v, int t) {
    const auto t0 = std::chrono::steady_clock::now();
    RenderControl c;
    c.threads = t;
    const RenderResult img = e.render(v, c);
    return seconds_since(t0);
  };
  ProgressBar bar("thread scaling");
  // Warm-up: the first rotation after bricking runs slower.
  for (const View& v : views) timed(v, 1), timed(v, n);
  ThreadScaling r;
  for (int rep = 0; rep < repeats; ++rep) {
    bar.update(double(rep) / repeats, std::to_string(rep) + "/" + std::to_string(repeats) + " repetitions");
    r.probe_before.push_back(core_probe(n));
    double s1 = 0, sn = 0;
    for (int i = 0; i < frames; ++i) {
      if (i % 2 == 0) {
        s1 += timed(views[size_t(i)], 1);
        sn += timed(views[size_t(i)], n);
      } else {
        sn += timed(views[size_t(i)], n);
        s1 += timed(views[size_t(i)], 1);
      }
    }
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<std::thread> pool;
    for (int w = 0; w < n; ++w)
      pool.emplace_back([&, w] {
        for (int i = w; i < frames; i += n) timed(views[size_t(i)], 1);
      });
    for (auto& t : pool) t.join();
    const double together = seconds_since(t0);
    r.ms1.push_back(s1 / frames * 1e3);
    r.msn.push_back(sn / frames * 1e3);
    r.ratios.push_back(s1 / sn);
    r.independent.push_back(s1 / together);
    r.probe_after.push_back(core_probe(n));
    if (std::max(r.probe_before.back(), r.probe_after.back()) <= kQuietProbe) r.quiet_ratios.push_back(s1 / sn);
  }
  return r;
}

/// "min_ms": ..., "median_ms": ..., "avg_ms": ..., "max_ms": ... of per-frame times.
std::string timing_json(const Timing& t) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(3) << "\"min_ms\": " << t.min() * 1e3 << ", \"median_ms\": " << t.median() * 1e3
    << ", \"avg_ms\": " << t.avg() * 1e3 << ", \"max_ms\": " << t.max() * 1e3 << ", \"paths\": {";
  for (size_t i = 0; i < t.paths.size(); ++i)
    o << (i ? ", " : "") << "\"" << t.path_label(t.paths[i].first) << "\": " << t.paths[i].second;
  o << "}";
  return o.str();
}

/// bench --modes: each variant renders every frame of the rotation on the same engine (one without skipping for
/// the noskip variants), in an order that rotates from frame to frame, so all see the same phases of the machine.
void compare_variants(const Volume& vol, const RendererOptions& base, const ViewParams& p, const RenderOptions& r0,
                      int frames, const std::vector<Variant>& vs, std::ostringstream& js) {
  RendererOptions o = base;
  o.level = EngineLevel::Parallel;
  const Renderer skipping(vol, with_bricking_progress(o, "bricking"));
  std::unique_ptr<Renderer> plain;
  if (std::any_of(vs.begin(), vs.end(), [](const Variant& v) { return v.noskip; })) {
    Schedule s = schedule_of(EngineLevel::Parallel, o.block, o.threads);
    s.skipping = false;
    o.schedule = s;
    plain = std::make_unique<Renderer>(vol, with_bricking_progress(o, "bricking (no skipping)"));
  }
  std::vector<Timing> t(vs.size());
  std::vector<ModeParams> other(vs.size());
  std::vector<RenderOptions> other_r(vs.size(), r0);
  for (size_t j = 0; j < vs.size(); ++j)
    if (!vs[j].other.empty()) {
      RenderOptions& r = other_r[j];  // the command's options, unless the variant names its own
      r.mode = vs[j].other;
      if (r.mode == "vrt" || r.mode == "mida") {
        if (!vs[j].arg.empty()) r.tf = vs[j].arg;
        if (!vs[j].shading) r.shading = "off";
        if (r.mode == "mida") r.shading = "on";
        if (vs[j].gamma) r.mida_gamma = *vs[j].gamma;
      }
      if (r.mode == "dmip" && !vs[j].arg.empty()) r.depth_cue = parse_number("--modes", vs[j].arg);
      if (r.mode == "lmip") r.threshold = vs[j].arg;
      other[j] = mode_params(r, skipping.info());
    }
  ProgressBar bar("rendering");
  for (int pass = 0; pass < 2; ++pass)  // a warm-up pass, then the timed one
    for (int i = 0; i < frames; ++i) {
      for (size_t j = 0; j < vs.size(); ++j) {
        const Variant& v = vs[(j + size_t(i)) % vs.size()];
        ViewParams q = p;
        q.mode = v.mode;
        if (v.elevation) q.elevation = *v.elevation;
        if (v.slab > 0) q.slab = v.slab, q.slab_offset = 0;
        const Renderer& e = v.noskip ? *plain : skipping;
        const View view = rotation_view(e, q, i, frames);
        Timing& tv = t[(j + size_t(i)) % vs.size()];
        if (!v.other.empty()) {
          tv.vrt = true;
          const size_t at = (j + size_t(i)) % vs.size();
          const auto t0 = std::chrono::steady_clock::now();
          render_mode(e, view, other[at], other_r[at]);
          if (pass == 1) tv.add(seconds_since(t0), Path::Auto);
          continue;
        }
        const auto t0 = std::chrono::steady_clock::now();
        const RenderResult img = e.render(view);
        if (pass == 1) tv.add(seconds_since(t0), img.stats.path);
      }
      bar.update((pass * frames + i + 1) / (2.0 * frames));
    }
  bar.done();
  std::cout << "variant                 min ms  median ms    avg ms    max ms   median / first   paths (frames)\n";
  js << ", \"variants\": [";
  for (size_t j = 0; j < vs.size(); ++j) {
    std::cout << std::left << std::setw(20) << vs[j].name << std::right << std::fixed << std::setprecision(2)
              << std::setw(10) << t[j].min() * 1e3 << std::setw(11) << t[j].median() * 1e3 << std::setw(10)
              << t[j].avg() * 1e3 << std::setw(10) << t[j].max() * 1e3 << std::setw(12) << t[j].median() / t[0].median()
              << "x   " << t[j].paths_text() << "\n";
    js << (j ? ", " : "") << "{\"variant\": \"" << vs[j].name << "\", " << timing_json(t[j]) << "}";
  }
  js << "]";
}

}  // namespace

int cmd_bench(const InputOptions& in, const RenderOptions& r, int frames, int repeats, const std::string& json,
              const std::string& block_sizes, const std::string& csv, const std::string& modes,
              const std::string& elevations) {
  const ViewParams p = view_params(r);
  const RendererOptions base = engine_options(r, in);
  const std::vector<int> sizes = parse_block_sizes(block_sizes);
  const auto t_load = std::chrono::steady_clock::now();
  const Loaded l = load(in);
  const double load_s = seconds_since(t_load);
  const Volume& vol = l.volume;
  const ViewSetup first = make_view(vol.dims, vol.spacing, p);
  const std::string simd = base.simd_target.empty() ? simd_targets().front() : base.simd_target;
  const int threads = base.threads > 0 ? base.threads : tbb::info::default_concurrency();
  std::cout << "mipcast bench: " << in.inputs.front() << " " << vol.dims[0] << "x" << vol.dims[1] << "x" << vol.dims[2]
            << " at " << first.width << "x" << first.height << ", " << frames
            << " frames of a rotation about z (elevation " << p.elevation << "), mode " << mode_name(p.mode)
            << (p.slab > 0 ? ", slab " + std::to_string(p.slab) + " mm" : "") << (p.crop ? ", cropped" : "")
            << ", SIMD " << simd << ", block " << base.block << ", " << threads << " thread(s) for parallel\n";
  std::cout << std::fixed << std::setprecision(2) << "load " << load_s * 1e3 << " ms (" << vol.voxel_count() * 2 / 1e6
            << " MB of 16-bit voxels); times below are per frame, render only\n";
  std::ostringstream js;
  js << std::fixed << std::setprecision(3);
  js << "{\"input\": " << json_string(in.inputs.front()) << ", \"dims\": [" << vol.dims[0] << ", " << vol.dims[1]
     << ", " << vol.dims[2] << "], \"image\": [" << first.width << ", " << first.height << "], \"frames\": " << frames
     << ", \"mode\": \"" << mode_name(p.mode) << "\", \"slab_mm\": " << p.slab << ", \"simd\": \"" << simd
     << "\", \"threads\": " << threads << ", \"load_ms\": " << load_s * 1e3;
  if (!modes.empty() || !elevations.empty()) {
    compare_variants(vol, base, p, r, frames,
                     modes.empty() ? parse_elevations(elevations, p.mode) : parse_variants(modes), js);
    js << "}\n";
  } else if (sizes.empty()) {
    std::vector<LevelResult> res;
    std::cout
        << "level         min ms  median ms    avg ms    max ms   speedup   total   bricking ms   paths (frames)\n";
    js << ", \"levels\": [";
    for (EngineLevel lvl : {EngineLevel::Simple, EngineLevel::Blocked, EngineLevel::Superscalar, EngineLevel::Skipping,
                            EngineLevel::Parallel}) {
      RendererOptions o = base;
      o.level = lvl;
      const Renderer e(vol, with_bricking_progress(o, std::string("bricking (") + level_name(lvl) + ")"));
      const Timing t = time_rotation(e, p, frames, std::string("bench ") + level_name(lvl));
      const double prev = res.empty() ? t.avg() : res.back().t.avg();
      const double simple = res.empty() ? t.avg() : res.front().t.avg();
      std::cout << std::left << std::setw(12) << level_name(lvl) << std::right << std::setw(8) << t.min() * 1e3
                << std::setw(11) << t.median() * 1e3 << std::setw(10) << t.avg() * 1e3 << std::setw(10) << t.max() * 1e3
                << std::setw(9) << prev / t.avg() << "x" << std::setw(7) << simple / t.avg() << "x" << std::setw(14)
                << e.bricking_seconds() * 1e3 << "   " << t.paths_text() << "\n";
      js << (res.empty() ? "" : ", ") << "{\"level\": \"" << level_name(lvl) << "\", " << timing_json(t)
         << ", \"bricking_ms\": " << e.bricking_seconds() * 1e3 << "}";
      res.push_back({level_name(lvl), t});
    }
    js << "]";
    const double floor_ms = streaming_pass_ms(vol, threads, 5), floor1 = streaming_pass_ms(vol, 1, 5);
    const double par = res.back().t.avg() * 1e3;
    std::cout << "streaming pass over the volume (max along z, SIMD " << simd << "): " << floor_ms << " ms with "
              << threads << " thread(s), " << floor1 << " ms with 1; parallel avg = " << par / floor_ms
              << "x the floor, skipping avg = " << res[3].t.avg() * 1e3 / floor1 << "x the 1-thread floor\n";
    js << ", \"streaming_ms\": " << floor_ms << ", \"streaming_1thread_ms\": " << floor1;
    if (threads > 1) {
      const ThreadScaling ts = thread_scaling(vol, base, p, frames, threads, repeats);
      std::cout << "thread scaling (rotation at 1 / " << threads << " threads, frames interleaved on one engine; in "
                << "brackets: " << threads << " independent 1-thread renders at once, and the core probe before / "
                << "after):";
      for (size_t i = 0; i < ts.ratios.size(); ++i)
        std::cout << " " << ts.ms1[i] << "/" << ts.msn[i] << " ms = " << ts.ratios[i] << "x (" << ts.independent[i]
                  << "x; " << ts.probe_before[i] << "/" << ts.probe_after[i] << ");";
      std::cout << " median " << median_of(ts.ratios) << "x (independent " << median_of(ts.independent) << "x)\n";
      std::cout << "quiet repetitions (core probe <= " << kQuietProbe << " before and after: " << threads
                << " cores free): " << ts.quiet_ratios.size() << " of " << ts.ratios.size();
      if (!ts.quiet_ratios.empty()) std::cout << ", median " << median_of(ts.quiet_ratios) << "x";
      std::cout << "\n";
      js << ", \"thread_speedups\": " << json_array(ts.ratios)
         << ", \"thread_speedup_median\": " << median_of(ts.ratios)
         << ", \"independent_speedups\": " << json_array(ts.independent)
         << ", \"independent_speedup_median\": " << median_of(ts.independent)
         << ", \"quiet_speedups\": " << json_array(ts.quiet_ratios);
      if (!ts.quiet_ratios.empty()) js << ", \"quiet_speedup_median\": " << median_of(ts.quiet_ratios);
    }
    js << "}\n";
  } else {
    std::ostringstream c;
    c << std::fixed << std::setprecision(3) << "block,min_ms,median_ms,avg_ms,max_ms,bricking_ms\n";
    std::cout << "block   min ms  median ms    avg ms    max ms   bricking ms   paths (frames)\n";
    js << ", \"level\": \"" << level_name(base.level) << "\", \"blocks\": [";
    for (size_t i = 0; i < sizes.size(); ++i) {
      RendererOptions o = base;
      o.block = sizes[i];
      const Renderer e(vol, with_bricking_progress(o, "bricking (block " + std::to_string(sizes[i]) + ")"));
      const Timing t = time_rotation(e, p, frames, "bench block " + std::to_string(sizes[i]));
      std::cout << std::setw(5) << sizes[i] << std::setw(9) << t.min() * 1e3 << std::setw(11) << t.median() * 1e3
                << std::setw(10) << t.avg() * 1e3 << std::setw(10) << t.max() * 1e3 << std::setw(14)
                << e.bricking_seconds() * 1e3 << "   " << t.paths_text() << "\n";
      c << sizes[i] << "," << t.min() * 1e3 << "," << t.median() * 1e3 << "," << t.avg() * 1e3 << "," << t.max() * 1e3
        << "," << e.bricking_seconds() * 1e3 << "\n";
      js << (i ? ", " : "") << "{\"block\": " << sizes[i] << ", " << timing_json(t)
         << ", \"bricking_ms\": " << e.bricking_seconds() * 1e3 << "}";
    }
    js << "]}\n";
    const std::string out = csv.empty() ? "block-sizes.csv" : csv;
    write_file_atomic(out, c.str());
    std::cout << "wrote " << out << "\n";
  }
  if (!json.empty()) write_file_atomic(json, js.str());
  return 0;
}

}  // namespace mipcast::cli
