// --mpi over Open MPI (docs/distributed.md). The ranks meet at fixed points only: the load, the bricking, and per
// frame the view from rank 0, a status and the reduction of the partial images. An error on any rank at one of
// those points becomes the same error on every rank (rank 0 prints it); an error of rank 0 between them reaches
// the others as a stop in place of the next view.
#include "mpi.hpp"

// The C API only (Open MPI's header would also declare its deprecated C++ bindings).
#define OMPI_SKIP_MPICXX 1
#include <mpi.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <thread>
#include <type_traits>

#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/vrt.hpp"
#include "open.hpp"
#include "progress.hpp"

namespace mipcast::cli {

namespace {

int g_rank = 0, g_size = 1;
bool g_joined = false;  // this rank has been to a meeting point (an error before one joins the first)

double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// Runs f on every rank. When it throws on any rank, every rank throws the error of the lowest such rank.
template <class F>
void together(F&& f) {
  std::string msg;
  try {
    f();
  } catch (const std::exception& e) {
    msg = error_message(e);
  }
  g_joined = true;
  const int mine = msg.empty() ? g_size : g_rank;
  int first = g_size;
  MPI_Allreduce(&mine, &first, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
  if (first == g_size) return;
  int len = int(msg.size());
  MPI_Bcast(&len, 1, MPI_INT, first, MPI_COMM_WORLD);
  msg.resize(size_t(len));
  MPI_Bcast(msg.data(), len, MPI_CHAR, first, MPI_COMM_WORLD);
  throw Error(first == 0 ? msg : "rank " + std::to_string(first) + ": " + msg);
}

// The view of the next frame, or a stop (go == 0), from rank 0.
struct FrameMsg {
  int go = 1;
  ViewParams p;
};
static_assert(std::is_trivially_copyable_v<FrameMsg>);

// The ranks on this machine (sharing its cores).
int local_ranks() {
  MPI_Comm local;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, 0, MPI_INFO_NULL, &local);
  int n = 1;
  MPI_Comm_size(local, &n);
  MPI_Comm_free(&local);
  return n;
}

// The reduction of partial images across ranks: one operation for every mode, the library's merge of its accumulators
// (merge_accumulators), over a datatype per mode of accumulator_size bytes that carries the mode as an attribute.
class Reduction {
 public:
  Reduction() {
    MPI_Type_create_keyval(MPI_TYPE_NULL_COPY_FN, MPI_TYPE_NULL_DELETE_FN, &key_, nullptr);
    MPI_Op_create(&merge, 1, &op_);
  }
  ~Reduction() {
    for (auto& [mode, type] : types_) MPI_Type_free(&type);
    MPI_Op_free(&op_);
    MPI_Type_free_keyval(&key_);
  }
  // Reduces p's accumulators into rank 0's.
  void reduce(PartialImage& p) {
    const std::span<std::byte> bytes = accumulator_bytes(p);
    const size_t n = bytes.size() / accumulator_size(p.mode);
    void* in = g_rank == 0 ? MPI_IN_PLACE : bytes.data();
    MPI_Reduce(in, bytes.data(), int(n), type_of(p.mode), op_, 0, MPI_COMM_WORLD);
  }

 private:
  static int key_;
  MPI_Op op_ = MPI_OP_NULL;
  std::vector<std::pair<Mode, MPI_Datatype>> types_;
  MPI_Datatype type_of(Mode m) {
    for (const auto& [mode, type] : types_)
      if (mode == m) return type;
    MPI_Datatype t;
    MPI_Type_contiguous(int(accumulator_size(m)), MPI_BYTE, &t);
    MPI_Type_commit(&t);
    MPI_Type_set_attr(t, key_, reinterpret_cast<void*>(intptr_t(m)));
    types_.emplace_back(m, t);
    return t;
  }
  static void merge(void* in, void* inout, int* len, MPI_Datatype* type) {
    void* mode = nullptr;
    int found = 0;
    MPI_Type_get_attr(*type, key_, &mode, &found);
    merge_accumulators(Mode(reinterpret_cast<intptr_t>(mode)), in, inout, size_t(*len));
  }
};
int Reduction::key_ = MPI_KEYVAL_INVALID;

/// Times of the last frame on rank 0.
struct FrameTimes {
  double render_s = 0;  // the slowest rank's render_partial
  double mine_s = 0;    // this rank's
  double reduce_s = 0;  // MPI_Reduce of the partial images, on rank 0
  double frame_s = 0;   // from the view's broadcast to the finished image, on rank 0
  size_t bytes = 0;     // bytes of partial images sent per frame, all ranks
};

class DistributedScene : public Scene {
 public:
  DistributedScene(std::unique_ptr<Renderer> r, int axis) : r_(std::move(r)), axis_(axis) {}
  ~DistributedScene() override {
    if (stopped_) return;
    FrameMsg m;
    m.go = 0;
    MPI_Bcast(&m, sizeof m, MPI_BYTE, 0, MPI_COMM_WORLD);  // rank 0 is done: the others stop waiting
  }
  const Renderer& renderer() const override { return *r_; }
  bool root() const override { return g_rank == 0; }
  const FrameTimes& last() const { return last_; }

  RenderResult render(const View& v) override {
    const double t0 = now_s();
    PartialImage& part = part_;  // kept between frames: fresh buffers made each reduction several times slower
    const double render_s = render_part(v, [&](const View& view) { r_->render_partial(view, part); });
    const RenderStats sums = gather_stats(part.stats, render_s);
    const double t2 = now_s();
    reduction_.reduce(part);
    last_.bytes = accumulator_bytes(part).size();
    last_.bytes *= size_t(g_size - 1);
    last_.reduce_s = now_s() - t2;
    RenderResult res;
    if (g_rank == 0) {
      res.image = r_->finish(part);
      res.stats = sums;
    }
    last_.frame_s = res.stats.seconds = now_s() - t0;
    return res;
  }

  // Each rank renders its part; rank 0 gathers the images (the ranks' parts lie in increasing order of their planes)
  // and composites them in depth order.
  ColorResult render_vrt(const View& v, const VrtParams& p) override {
    const double t0 = now_s();
    ColorResult mine;
    const double render_s = render_part(v, [&](const View& view) { mine = r_->render_vrt(view, p); });
    const RenderStats sums = gather_stats(mine.stats, render_s);
    const double t2 = now_s();
    const size_t n = mine.image.rgba.size();
    std::vector<float> all(g_rank == 0 ? n * size_t(g_size) : 0);
    MPI_Gather(mine.image.rgba.data(), int(n), MPI_FLOAT, all.data(), int(n), MPI_FLOAT, 0, MPI_COMM_WORLD);
    ColorResult res;
    if (g_rank == 0) {
      std::vector<ColorImage> parts(static_cast<size_t>(g_size));
      std::vector<const ColorImage*> ptrs;
      for (int i = 0; i < g_size; ++i) {
        parts[size_t(i)].width = mine.image.width;
        parts[size_t(i)].height = mine.image.height;
        parts[size_t(i)].rgba.assign(all.begin() + ptrdiff_t(n) * i, all.begin() + ptrdiff_t(n) * (i + 1));
        ptrs.push_back(&parts[size_t(i)]);
      }
      res.image = compose_vrt_parts(v.setup(), axis_, ptrs);
      res.stats = sums;
    }
    last_.bytes = n * sizeof(float) * size_t(g_size - 1);
    last_.reduce_s = now_s() - t2;
    last_.frame_s = res.stats.seconds = now_s() - t0;
    return res;
  }

 private:
  // Broadcasts the view from rank 0, draws this rank's part with `draw(view)` on every rank (an error on one stops
  // them all) and returns the time it took.
  template <class F>
  double render_part(const View& v, const F& draw) {
    FrameMsg m;
    m.p = v.params();
    MPI_Bcast(&m, sizeof m, MPI_BYTE, 0, MPI_COMM_WORLD);
    if (!m.go) {
      stopped_ = true;
      throw RankStopped{};
    }
    double render_s = 0;
    try {
      together([&] {
        const View view = g_rank == 0 ? v : r_->view(m.p);
        const double t1 = now_s();
        draw(view);
        render_s = now_s() - t1;
      });
    } catch (...) {
      stopped_ = true;  // every rank leaves the frames here
      throw;
    }
    return render_s;
  }
  // The ranks' counts summed on rank 0; the slowest rank's render time and this rank's in last_.
  RenderStats gather_stats(const RenderStats& mine, double render_s) {
    double slowest = 0;
    MPI_Reduce(&render_s, &slowest, 1, MPI_DOUBLE, MPI_MAX, 0, MPI_COMM_WORLD);
    uint64_t counts[3] = {mine.samples, mine.blocks_cast, mine.blocks_skipped}, sums[3] = {};
    MPI_Reduce(counts, sums, 3, MPI_UINT64_T, MPI_SUM, 0, MPI_COMM_WORLD);
    last_.render_s = slowest;
    last_.mine_s = render_s;
    RenderStats s;
    s.samples = sums[0];
    s.blocks_cast = sums[1];
    s.blocks_skipped = sums[2];
    return s;
  }

  std::unique_ptr<Renderer> r_;
  int axis_ = 2;  // the parts' split axis (canonical)
  PartialImage part_;
  Reduction reduction_;
  FrameTimes last_;
  bool stopped_ = false;
};

std::unique_ptr<DistributedScene> open_distributed(const InputOptions& in, RendererOptions o,
                                                   const std::function<void(const VolumeInfo&)>& check, double& load_s,
                                                   bool vrt = false) {
  if (!resolve_schedule(o).bricked) throw Error("--engine: --mpi needs a bricked level (not simple)");
  Loaded l;
  int axis = 2;
  together([&] {
    const double t0 = now_s();
    LoadOptions lo = in.to_load_options();
    lo.part = [&](const std::array<int64_t, 3>& dims, int a) {  // runs in the reader's child process
      const int64_t layers = block_layers(dims[a], o.block);
      if (g_size > layers)
        throw Error("--mpi: " + std::to_string(g_size) + " ranks, but the volume has only " + std::to_string(layers) +
                    " block layers of " + std::to_string(o.block) + " planes along its slice axis");
      std::array<int64_t, 2> planes = split_planes(dims, a, g_size, o)[size_t(g_rank)];
      if (vrt) {  // a block layer of each neighbour, for the gradients at the part's boundaries
        planes[0] = std::max<int64_t>(0, planes[0] - o.block);
        planes[1] = std::min<int64_t>(dims[a] - 1, planes[1] + o.block);
      }
      return planes;
    };
    l = load(in, lo);
    axis = l.info.axis_to_canonical[2];
    l.volume.update_range();
    load_s = now_s() - t0;
  });
  // A signed part loads as int16; the whole's values decide its storage (storage_type), for the parts too.
  int min_value = l.volume.value(l.volume.min_raw), whole_min_value = 0;
  MPI_Allreduce(&min_value, &whole_min_value, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
  if (storage_type(whole_min_value) == ValueType::U16) make_unsigned(l.volume);
  // The whole volume: the same geometry and value mapping on every rank, and the range over all parts.
  int range[2] = {l.volume.min_raw, -int(l.volume.max_raw)}, whole_range[2];
  MPI_Allreduce(range, whole_range, 2, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
  VolumeInfo whole = volume_info(l.volume);
  whole.dims = l.place.whole_dims;
  whole.min_raw = uint16_t(whole_range[0]);
  whole.max_raw = uint16_t(-whole_range[1]);
  double same[9] = {double(whole.type),    whole.map.slope,       whole.map.intercept,
                    whole.spacing[0],      whole.spacing[1],      whole.spacing[2],
                    double(whole.dims[0]), double(whole.dims[1]), double(whole.dims[2])};
  double lo[9], hi[9];
  MPI_Allreduce(same, lo, 9, MPI_DOUBLE, MPI_MIN, MPI_COMM_WORLD);
  MPI_Allreduce(same, hi, 9, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
  together([&] {
    if (!std::equal(lo, lo + 9, hi))
      throw Error(in.inputs.front() + ": the ranks' parts differ in value type, value mapping, spacing or dims");
    check(whole);
  });
  if (o.threads == 0) o.threads = std::max(1, int(std::thread::hardware_concurrency()) / local_ranks());
  const int64_t part_planes = l.volume.dims[axis];
  std::unique_ptr<Renderer> r;
  together([&] {
    PartOf part;
    part.place = l.place;
    part.min_raw = whole.min_raw;
    part.max_raw = whole.max_raw;
    if (vrt) {
      part.own_axis = axis;
      part.own = split_planes(whole.dims, axis, g_size, o)[size_t(g_rank)];
    }
    r = std::make_unique<Renderer>(std::move(l.volume), part, with_bricking_progress(o, "bricking (rank 0)"));
  });
  // Where the parts are, for the chatter of rank 0.
  const int64_t mine[2] = {l.place.origin[axis], l.place.origin[axis] + part_planes};
  std::vector<int64_t> all(2 * size_t(g_size));
  MPI_Gather(mine, 2, MPI_INT64_T, all.data(), 2, MPI_INT64_T, 0, MPI_COMM_WORLD);
  if (g_rank == 0) {
    chatter() << g_size << " ranks, " << r->threads() << " thread(s) each; planes along "
              << "xyz"[axis] << ":";
    for (int i = 0; i < g_size; ++i) chatter() << " " << all[2 * size_t(i)] << ".." << all[2 * size_t(i) + 1] - 1;
    chatter() << "\n";
  }
  return std::make_unique<DistributedScene>(std::move(r), axis);
}

}  // namespace

bool mpi_built() { return true; }

MpiSession::MpiSession() {
  MPI_Init(nullptr, nullptr);
  MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
  MPI_Comm_size(MPI_COMM_WORLD, &g_size);
}

MpiSession::~MpiSession() { MPI_Finalize(); }

bool MpiSession::root() const { return g_rank == 0; }

void MpiSession::fail(const std::string& message) {
  // A rank that fails before its first meeting point brings its error to the others' first one.
  if (!g_joined) try {
      together([&] { throw Error(message); });
    } catch (const Error&) {
    }
}

std::unique_ptr<Scene> open_distributed_scene(const InputOptions& in, const RendererOptions& o,
                                              const std::function<void(const VolumeInfo&)>& check, double& load_s,
                                              bool vrt) {
  return open_distributed(in, o, check, load_s, vrt);
}

int cmd_bench_mpi(const InputOptions& in, const RenderOptions& r, int frames, const std::string& json) {
  const ViewParams p = view_params(r);
  double load_s = 0;
  const auto scene = open_distributed(
      in, engine_options(r, in), [&](const VolumeInfo& v) { make_view(v.dims, v.spacing, p); }, load_s);
  const Renderer& e = scene->renderer();
  std::vector<double> render, reduce, frame, mine;
  size_t bytes = 0;
  ProgressBar bar("bench --mpi");
  for (int i = 0; i < frames; ++i) {
    ViewParams q = p;
    q.azimuth = 360.0 * i / frames;
    scene->render(e.view(q));
    render.push_back(scene->last().render_s);
    mine.push_back(scene->last().mine_s);
    reduce.push_back(scene->last().reduce_s);
    frame.push_back(scene->last().frame_s);
    bytes = scene->last().bytes;
    bar.update(double(i + 1) / frames, std::to_string(i + 1) + "/" + std::to_string(frames));
  }
  bar.done();
  // Each rank's median render: how evenly the parts share the work.
  std::sort(mine.begin(), mine.end());
  const double my_median = mine.empty() ? 0 : mine[mine.size() / 2];
  std::vector<double> medians(static_cast<size_t>(g_size));
  MPI_Gather(&my_median, 1, MPI_DOUBLE, medians.data(), 1, MPI_DOUBLE, 0, MPI_COMM_WORLD);
  if (g_rank != 0) return 0;
  const ViewSetup first = make_view(e.info().dims, e.info().spacing, p);
  std::cout << "mipcast bench --mpi: " << in.inputs.front() << " " << e.info().dims[0] << "x" << e.info().dims[1] << "x"
            << e.info().dims[2] << " at " << first.width << "x" << first.height << ", " << frames
            << " frames of a rotation about z (elevation " << p.elevation << "), mode " << mode_name(p.mode) << ", "
            << g_size << " ranks x " << e.threads() << " thread(s), SIMD " << e.simd_target() << ", block "
            << engine_options(r, in).block << "\n";
  std::cout << std::fixed << std::setprecision(3) << "load " << load_s * 1e3 << " ms and bricking "
            << e.bricking_seconds() * 1e3 << " ms (rank 0); per frame, " << bytes
            << " bytes of partial images sent (all ranks)\n";
  std::cout << "median render per rank (ms):";
  for (double m : medians) std::cout << " " << m * 1e3;
  std::cout << "\nper frame                 min ms  median ms    avg ms    max ms\n";
  std::ostringstream js;
  js << std::fixed << std::setprecision(4) << "{\"input\": \"" << in.inputs.front() << "\", \"ranks\": " << g_size
     << ", \"threads_per_rank\": " << e.threads() << ", \"image\": [" << first.width << ", " << first.height
     << "], \"frames\": " << frames << ", \"bytes_per_frame\": " << bytes << ", \"load_ms\": " << load_s * 1e3
     << ", \"bricking_ms\": " << e.bricking_seconds() * 1e3;
  for (auto [name, key, t] :
       {std::tuple{"slowest rank render", "render", &render}, std::tuple{"reduction", "reduce", &reduce},
        std::tuple{"composed frame", "frame", &frame}}) {
    std::vector<double> s = *t;
    std::sort(s.begin(), s.end());
    const double med = s.size() % 2 ? s[s.size() / 2] : (s[s.size() / 2 - 1] + s[s.size() / 2]) / 2;
    double avg = 0;
    for (double x : s) avg += x / double(s.size());
    std::cout << std::left << std::setw(22) << name << std::right << std::setw(10) << s.front() * 1e3 << std::setw(11)
              << med * 1e3 << std::setw(10) << avg * 1e3 << std::setw(10) << s.back() * 1e3 << "\n";
    js << ", \"" << key << "_ms\": {\"min\": " << s.front() * 1e3 << ", \"median\": " << med * 1e3
       << ", \"avg\": " << avg * 1e3 << ", \"max\": " << s.back() * 1e3 << "}";
  }
  js << "}\n";
  if (!json.empty()) write_file_atomic(json, js.str());
  return 0;
}

}  // namespace mipcast::cli
