// The public renderer: a thin layer over the engine that owns its views.
#include "mipcast/renderer.hpp"

#include <algorithm>
#include <chrono>
#include <mutex>
#include <type_traits>

#include "mipcast/brickfile.hpp"
#include "mipcast/error.hpp"
#include "mipcast/vrt.hpp"
#include "src/render/brickfile.hpp"
#include "src/render/engine.hpp"
#include "src/render/reducer.hpp"
#include "src/render/segment.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {

struct Renderer::Impl {
  Engine engine;
  std::string description;
  template <class... A>
  explicit Impl(A&&... a) : engine(std::forward<A>(a)...) {}
};

Renderer::Renderer(Volume&& vol, const RendererOptions& opt) : impl_(std::make_unique<Impl>(std::move(vol), opt)) {}
Renderer::Renderer(const Volume& vol, const RendererOptions& opt) : impl_(std::make_unique<Impl>(vol, opt)) {}
Renderer::Renderer(const VolumeBuffer& buf, const RendererOptions& opt) : impl_(std::make_unique<Impl>(buf, opt)) {}
Renderer::Renderer(Volume&& part, const PartOf& whole, const RendererOptions& opt)
    : impl_(std::make_unique<Impl>(std::move(part), whole, opt)) {}
Renderer::Renderer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Renderer::~Renderer() = default;

void Renderer::save_bricks(const std::string& path, const std::string& description,
                           const std::function<void(double)>& progress) const {
  if (!impl_->engine.schedule().bricked) throw Error("engine level", "a brick file needs a bricked level");
  write_brick_file(path, impl_->engine.bricks(), info(), description, progress);
}

Renderer Renderer::open_bricks(const std::string& path, const RendererOptions& opt) {
  BrickFile f = open_brick_file(path, opt.progress, opt.memory_limit);
  auto impl = std::make_unique<Impl>(std::move(f.bricks), f.info, opt);
  impl->description = std::move(f.description);
  return Renderer(std::move(impl));
}

namespace {

// A part to brick: its voxels as a source (placed), and the values they hold.
struct PartSource {
  BrickSource src;
  ValueType type = ValueType::U16;
  ValueMap map;
};

struct BuiltParts {
  BrickedVolume bricks;
  VolumeInfo info;
  double seconds = 0;
};

// The parts `next` gives, bricked into one whole storage (Renderer::from_parts).
BuiltParts brick_parts(const std::function<bool(PartSource&)>& next, const RendererOptions& opt) {
  const Schedule schedule = resolve_schedule(opt);
  if (!schedule.bricked) throw Error("part", "parts need a bricked level");
  BuiltParts out;
  BrickedVolume& whole = out.bricks;
  VolumeInfo& info = out.info;
  size_t parts = 0, blocks = 0, total = 0;
  std::vector<char> filled;
  for (PartSource p; next(p); p = PartSource()) {
    const auto t0 = std::chrono::steady_clock::now();
    BrickSource& src = p.src;
    if (src.place.whole_dims[0] == 0) src.place = PartPlace{src.dims, {0, 0, 0}};
    if (parts++ == 0) {
      info.dims = src.place.whole_dims;
      info.spacing = src.spacing;
      info.type = p.type;
      info.map = p.map;
      whole = BrickedVolume::whole(info.dims, src.spacing, p.type == ValueType::I16 ? ScalarType::I16 : ScalarType::U16,
                                   schedule.block, opt.memory_limit);
      total = whole.block_min.size();
      filled.assign(total, 0);
    } else if (src.place.whole_dims != info.dims || src.spacing != info.spacing || p.type != info.type ||
               p.map.slope != info.map.slope || p.map.intercept != info.map.intercept) {
      throw Error("part", "part " + std::to_string(parts) + " differs from the first in dims, spacing or values");
    }
    const std::vector<size_t> mine = whole.part_block_indices(src);
    for (size_t b : mine)
      if (filled[b]++) throw Error("part", "part " + std::to_string(parts) + " overlaps an earlier part");
    const size_t n = mine.size();
    whole.fill(src, [&](double f) {
      if (opt.progress) opt.progress((double(blocks) + f * double(n)) / double(total));
    });
    blocks += n;
    out.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  if (parts == 0) throw Error("part", "no part given");
  if (blocks != total)
    throw Error("part",
                "the parts hold " + std::to_string(blocks) + " of the volume's " + std::to_string(total) + " blocks");
  if (info.type == ValueType::I16 && storage_type(int32_t(whole.min_raw) - whole.bias) == ValueType::U16) {
    whole.make_unsigned();
    info.type = ValueType::U16;
  }
  info.min_raw = whole.min_raw;
  info.max_raw = whole.max_raw;
  return out;
}

}  // namespace

Renderer Renderer::from_parts(const std::function<bool(Volume& part, PartPlace& place)>& next,
                              const RendererOptions& opt) {
  Volume part;
  BuiltParts b = brick_parts(
      [&](PartSource& p) {
        part = Volume();
        PartPlace place;
        if (!next(part, place)) return false;
        if (part.raw.size() != part.voxel_count()) throw Error("part", "holds fewer voxels than its dims need");
        p.src = source_of(part);
        p.src.place = place;
        // Only the part that ends at the whole's far corner (the last layer) gives its pages back as it is
        // bricked: the others' memory serves the next part, and fresh pages cost more than reused ones.
        bool last = place.whole_dims[0] == 0;
        if (!last) {
          last = true;
          for (int a = 0; a < 3; ++a) last = last && place.origin[a] + part.dims[a] == place.whole_dims[a];
        }
        if (last) p.src.consume = &part;
        p.type = part.type;
        p.map = part.map;
        return true;
      },
      opt);
  auto impl = std::make_unique<Impl>(std::move(b.bricks), b.info, opt);
  impl->engine.set_bricking_seconds(b.seconds);
  return Renderer(std::move(impl));
}

Renderer Renderer::from_parts(const std::function<bool(BufferPart& part)>& next, const RendererOptions& opt) {
  BuiltParts b = brick_parts(
      [&](PartSource& p) {
        BufferPart part;
        if (!next(part)) return false;
        const VolumeBuffer& buf = part.buffer;
        check_buffer(buf);
        p.src = source_of(buf);
        p.src.place = part.place;
        p.src.give_back = part.file_mapping;
        p.type = buf.type == ScalarType::I16 ? ValueType::I16 : ValueType::U16;
        p.map = buf.map;
        return true;
      },
      opt);
  auto impl = std::make_unique<Impl>(std::move(b.bricks), b.info, opt);
  impl->engine.set_bricking_seconds(b.seconds);
  return Renderer(std::move(impl));
}

const std::string& Renderer::description() const { return impl_->description; }

Volume read_brick_file(const std::string& path, BrickFileInfo* info, const std::function<void(double)>& progress) {
  const BrickFile f = open_brick_file(path, progress);
  if (info) {
    info->volume = f.info;
    info->block = f.bricks.B;
    info->description = f.description;
  }
  Volume v = volume_from_bricks(f.bricks, f.info);
  if (const MappingWatch* w = f.bricks.data.watch()) w->check();  // the file changed while read
  return v;
}
int64_t reduced_pad(int64_t n, int factor) { return ((n + factor - 1) / factor * factor - n) / 2; }

Renderer Renderer::reduced(int factor, Mode mode, const RendererOptions& opt) const {
  if (factor != 2 && factor != 4) throw Error("factor", "must be 2 or 4");
  const Engine& e = impl_->engine;
  if (!e.schedule().bricked) throw Error("engine level", "a reduced volume needs a bricked level");
  const BrickedVolume& bv = e.bricks();
  if (bv.count != bv.nblocks) throw Error("part", "a reduced volume needs the whole volume");
  const VolumeInfo& in = e.info();
  Volume v;
  v.type = in.type;
  v.map = in.map;
  std::array<int64_t, 3> pad{};
  for (size_t a = 0; a < 3; ++a) {
    v.dims[a] = (in.dims[a] + factor - 1) / factor;
    v.spacing[a] = in.spacing[a] * factor;
    pad[a] = reduced_pad(in.dims[a], factor);
    if (v.dims[a] < 2) throw Error("factor", "leaves fewer than 2 voxels along an axis");
  }
  v.allocate("reduced volume", opt.memory_limit);
  const int64_t B = bv.B, E = B + 1;
  // The block that owns a voxel: the last block of an axis also owns its last plane.
  auto voxel = [&](int64_t x, int64_t y, int64_t z) {
    const int64_t b[3] = {std::min(x / B, bv.nblocks[0] - 1), std::min(y / B, bv.nblocks[1] - 1),
                          std::min(z / B, bv.nblocks[2] - 1)};
    return bv.block(bv.block_index(b[0], b[1], b[2]))[((x - b[0] * B) * E + (y - b[1] * B)) * E + (z - b[2] * B)];
  };
  // The voxels of cell c along axis a: [lo, hi).
  auto cell = [&](size_t a, int64_t c, int64_t& lo, int64_t& hi) {
    lo = std::max<int64_t>(0, c * factor - pad[a]);
    hi = std::min(in.dims[a], (c + 1) * factor - pad[a]);
  };
  // Cell columns along z, so that each block's z lines are read in order.
  parallel_for_each(int64_t(0), v.dims[1], [&](int64_t j) {
    int64_t z0, z1, y0, y1, x0, x1;
    cell(1, j, y0, y1);
    for (int64_t i = 0; i < v.dims[0]; ++i) {
      cell(0, i, x0, x1);
      for (int64_t k = 0; k < v.dims[2]; ++k) {
        cell(2, k, z0, z1);
        uint32_t lo = 65535, hi = 0;
        uint64_t sum = 0, n = 0;
        for (int64_t x = x0; x < x1; ++x)
          for (int64_t y = y0; y < y1; ++y)
            for (int64_t z = z0; z < z1; ++z) {
              const uint16_t r = voxel(x, y, z);
              lo = std::min<uint32_t>(lo, r);
              hi = std::max<uint32_t>(hi, r);
              sum += r;
              ++n;
            }
        v.raw[v.index(i, j, k)] = uint16_t(mode == Mode::Mip     ? hi
                                           : mode == Mode::MinIp ? lo
                                                                 : uint32_t((sum + n / 2) / n));
      }
    }
  });
  if (const MappingWatch* w = bv.data.watch()) w->check();  // the file changed while read
  v.update_range();
  return Renderer(std::move(v), opt);
}

std::vector<uint64_t> Renderer::raw_histogram() const {
  const Engine& e = impl_->engine;
  if (!e.schedule().bricked) throw Error("engine level", "a histogram needs a bricked level");
  const BrickedVolume& bv = e.bricks();
  if (bv.count != bv.nblocks) throw Error("part", "a histogram needs the whole volume");
  const VolumeInfo& in = e.info();
  const size_t bins = size_t(in.max_raw) - in.min_raw + 1;
  std::vector<uint64_t> out(bins, 0);
  std::mutex mu;
  const int64_t B = bv.B, E = B + 1;
  // Each voxel from the block that owns it: the last block of an axis also owns its last plane.
  auto owned = [&](size_t a, int64_t b, int64_t& lo, int64_t& hi) {
    lo = b * B;
    hi = b == bv.nblocks[a] - 1 ? in.dims[a] - 1 : lo + B - 1;
  };
  parallel_for_each(int64_t(0), bv.nblocks[0], [&](int64_t bx) {
    std::vector<uint64_t> local(bins, 0);
    int64_t x0, x1, y0, y1, z0, z1;
    owned(0, bx, x0, x1);
    for (int64_t by = 0; by < bv.nblocks[1]; ++by) {
      owned(1, by, y0, y1);
      for (int64_t bz = 0; bz < bv.nblocks[2]; ++bz) {
        owned(2, bz, z0, z1);
        const uint16_t* blk = bv.block(bv.block_index(bx, by, bz));
        for (int64_t x = x0; x <= x1; ++x)
          for (int64_t y = y0; y <= y1; ++y) {
            const uint16_t* line = blk + ((x - x0) * E + (y - y0)) * E;
            for (int64_t z = 0; z <= z1 - z0; ++z)
              if (const size_t i = size_t(line[z]) - in.min_raw; i < bins) ++local[i];  // (always: the range)
          }
      }
    }
    const std::lock_guard lock(mu);
    for (size_t i = 0; i < bins; ++i) out[i] += local[i];
  });
  if (const MappingWatch* w = bv.data.watch()) w->check();  // the file changed while read
  return out;
}

Renderer::Renderer(Renderer&&) noexcept = default;
Renderer& Renderer::operator=(Renderer&&) noexcept = default;

const VolumeInfo& Renderer::info() const { return impl_->engine.info(); }

View Renderer::view(const ViewParams& p) const {
  View v;
  v.params_ = p;
  v.setup_ = make_view(info().dims, info().spacing, p);
  v.owner_ = impl_.get();
  return v;
}

RenderStats Renderer::render_into(const View& v, std::span<uint16_t> out, const RenderControl& c) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  const size_t n = size_t(v.width()) * size_t(v.height());
  if (out.size() < n)
    throw Error("output buffer",
                "holds " + std::to_string(out.size()) + " values, the view needs " + std::to_string(n));
  const auto t0 = std::chrono::steady_clock::now();
  RenderCounters counters;
  impl_->engine.render_into(v.setup(), c.threads, out.data(), &counters, c.cancel);
  RenderStats s;
  s.samples = counters.samples;
  s.blocks_cast = counters.blocks_cast;
  s.blocks_skipped = counters.blocks_skipped;
  s.path = counters.path;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return s;
}

RenderResult Renderer::render(const View& v, const RenderControl& c) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  RenderResult r;
  r.image.width = v.width();
  r.image.height = v.height();
  r.image.type = info().type;
  r.image.map = info().map;
  r.image.raw.resize(size_t(v.width()) * size_t(v.height()));
  r.stats = render_into(v, r.image.raw, c);
  return r;
}

DepthImage Renderer::depth(const View& v, const Image& projection, const RenderControl& c) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  if (projection.width != v.width() || projection.height != v.height() ||
      projection.raw.size() != size_t(v.width()) * size_t(v.height()))
    throw Error("image", "not of the view's size");
  DepthImage d;
  d.width = v.width();
  d.height = v.height();
  d.mm.resize(projection.raw.size());
  impl_->engine.render_depth(v.setup(), projection.raw.data(), c.threads, d.mm.data(), c.cancel);
  return d;
}

ColorResult Renderer::render_vrt(const View& v, const VrtParams& p, const RenderControl& c) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  const auto t0 = std::chrono::steady_clock::now();
  ColorResult r;
  RenderCounters counters;
  impl_->engine.render_vrt(v.setup(), p, c.threads, r.image, &counters, c.cancel);
  r.stats.samples = counters.samples;
  r.stats.blocks_cast = counters.blocks_cast;
  r.stats.blocks_skipped = counters.blocks_skipped;
  r.stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

namespace {

template <class F>
RenderStats timed(const F& f) {
  const auto t0 = std::chrono::steady_clock::now();
  RenderCounters counters;
  f(&counters);
  RenderStats s;
  s.samples = counters.samples;
  s.blocks_cast = counters.blocks_cast;
  s.blocks_skipped = counters.blocks_skipped;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return s;
}

}  // namespace

RenderResult Renderer::render_dmip(const View& v, const DmipParams& p, const RenderControl& c,
                                   DepthImage* depth) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  RenderResult r;
  r.stats = timed(
      [&](RenderCounters* n) { impl_->engine.render_dmip(v.setup(), p, c.threads, r.image, depth, n, c.cancel); });
  return r;
}

RenderResult Renderer::render_lmip(const View& v, const LmipParams& p, const RenderControl& c,
                                   DepthImage* depth) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  RenderResult r;
  r.stats = timed(
      [&](RenderCounters* n) { impl_->engine.render_lmip(v.setup(), p, c.threads, r.image, depth, n, c.cancel); });
  return r;
}

ColorResult Renderer::render_mida(const View& v, const MidaParams& p, const RenderControl& c, DepthImage* depth) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  ColorResult r;
  r.stats = timed(
      [&](RenderCounters* n) { impl_->engine.render_mida(v.setup(), p, c.threads, r.image, depth, n, c.cancel); });
  return r;
}

PartialImage Renderer::render_partial(const View& v, const RenderControl& c) const {
  PartialImage p;
  render_partial(v, p, c);
  return p;
}

void Renderer::render_partial(const View& v, PartialImage& p, const RenderControl& c) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  const auto t0 = std::chrono::steady_clock::now();
  RenderCounters counters;
  impl_->engine.render_partial(v.setup(), c.threads, p, &counters, c.cancel);
  p.stats.samples = counters.samples;
  p.stats.blocks_cast = counters.blocks_cast;
  p.stats.blocks_skipped = counters.blocks_skipped;
  p.stats.path = counters.path;
  p.stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

Image Renderer::finish(const PartialImage& p) const { return impl_->engine.finish(p); }

Path Renderer::path(const View& v) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  return impl_->engine.path_for(v.setup());
}

void compose(PartialImage& into, const PartialImage& other) {
  if (into.mode != other.mode || into.width != other.width || into.height != other.height ||
      into.extreme.size() != other.extreme.size() || into.sums.size() != other.sums.size())
    throw Error("partial image", "composed with one of another mode or size");
  with_reducer(into.mode, [&](auto r) {
    using R = decltype(r);
    merge_accumulators(into.mode, R::accumulators(other).data(), R::accumulators(into).data(),
                       R::accumulators(into).size());
  });
}

size_t accumulator_size(Mode m) {
  return with_reducer(m, [](auto r) { return sizeof(typename decltype(r)::Acc); });
}

std::span<std::byte> accumulator_bytes(PartialImage& p) {
  return with_reducer(p.mode, [&](auto r) { return std::as_writable_bytes(std::span(decltype(r)::accumulators(p))); });
}

void merge_accumulators(Mode m, const void* from, void* into, size_t n) {
  with_reducer(m, [&](auto r) {
    using R = decltype(r);
    using Acc = typename R::Acc;
    // The compose kernels take distinct arrays; a partial image composed with itself takes the oracle's loop.
    const KernelsOf<R>& k = from == into ? scalar_kernels<R>() : simd_kernels<R>(best_simd_target());
    k.compose(static_cast<const Acc*>(from), static_cast<Acc*>(into), n);
  });
}

double streaming_pass_ms(const Volume& v, int threads, int repeats) {
  const size_t plane = size_t(v.dims[0]) * size_t(v.dims[1]);
  std::vector<uint16_t> out(plane);
  const auto compose = simd_kernels<MaxReducer>(best_simd_target()).compose;
  double best = 1e300;
  for (int rep = 0; rep < repeats; ++rep) {
    const auto t0 = std::chrono::steady_clock::now();
    parallel_chunks(0, plane, 4096, threads, [&](size_t lo, size_t hi) {
      std::copy(v.raw.begin() + lo, v.raw.begin() + hi, out.begin() + lo);
      for (int64_t k = 1; k < v.dims[2]; ++k) compose(v.raw.data() + size_t(k) * plane + lo, out.data() + lo, hi - lo);
    });
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e3);
  }
  return best;
}

int64_t block_layers(int64_t planes, int block) { return std::max<int64_t>(1, (planes - 2) / block + 1); }

std::vector<std::array<int64_t, 2>> split_planes(const std::array<int64_t, 3>& dims, int axis, int parts,
                                                 const RendererOptions& opt) {
  if (axis < 0 || axis > 2) throw Error("axis", "must be 0, 1 or 2");
  const int B = resolve_schedule(opt).block;
  check_block_edge(B);
  const int64_t n = dims[axis];
  if (n < 2) throw Error("dims", "each must be at least 2");
  const int64_t layers = block_layers(n, B);
  if (parts < 1 || parts > layers)
    throw Error("parts", "must be in 1.." + std::to_string(layers) + " (the block layers along axis " +
                             std::to_string(axis) + ")");
  std::vector<std::array<int64_t, 2>> out;
  int64_t layer = 0;
  for (int i = 0; i < parts; ++i) {
    const int64_t next = layer + layers / parts + (i < layers % parts ? 1 : 0);
    out.push_back({layer * B, next == layers ? n - 1 : next * B});
    layer = next;
  }
  return out;
}

const Schedule& Renderer::schedule() const { return impl_->engine.schedule(); }
int Renderer::threads() const { return impl_->engine.threads(); }
std::string Renderer::simd_target() const { return simd_target_name(impl_->engine.target()); }
double Renderer::bricking_seconds() const { return impl_->engine.bricking_seconds(); }

}  // namespace mipcast
