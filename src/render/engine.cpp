// Block traversal and scheduling of the fast engine. The geometry comes from ViewSetup (geometry.cpp),
// the sampling from sampling.hpp (scalar) and kernel.cpp (SIMD); this file only decides which samples
// each block takes, in which order blocks run, and on which thread.
#include "src/render/engine.hpp"

#include <tbb/info.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <numeric>
#include <type_traits>

#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/path_context.hpp"
#include "src/render/paths.hpp"
#include "src/render/reducer.hpp"
#include "src/render/segment.hpp"
#include "src/render/view_queries.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {

const char* level_name(EngineLevel l) {
  switch (l) {
    case EngineLevel::Simple:
      return "simple";
    case EngineLevel::Blocked:
      return "blocked";
    case EngineLevel::Superscalar:
      return "superscalar";
    case EngineLevel::Skipping:
      return "skipping";
    case EngineLevel::Parallel:
      return "parallel";
  }
  return "?";
}

EngineLevel parse_level(const std::string& s) {
  for (EngineLevel l : {EngineLevel::Simple, EngineLevel::Blocked, EngineLevel::Superscalar, EngineLevel::Skipping,
                        EngineLevel::Parallel})
    if (s == level_name(l)) return l;
  throw Error("engine level", "unknown level '" + s + "' (simple, blocked, superscalar, skipping, parallel)");
}

Schedule schedule_of(EngineLevel level, int block, int threads) {
  Schedule s;
  s.block = block;
  s.bricked = level != EngineLevel::Simple;
  s.simd = level >= EngineLevel::Superscalar;
  s.skipping = level >= EngineLevel::Skipping;
  s.threads = level == EngineLevel::Parallel ? threads : 1;
  s.exchange = level == EngineLevel::Parallel;
  return s;
}

// Workers' images kept between renders: fresh pages for every frame cost more than a fast frame's rays.
struct Engine::Scratch {
  template <class T>
  struct Pool {
    std::mutex m;
    std::vector<std::vector<T>> free;
    std::vector<T> take() {
      std::lock_guard<std::mutex> lock(m);
      if (free.empty()) return {};
      std::vector<T> buf = std::move(free.back());
      free.pop_back();
      return buf;
    }
    void give(std::vector<T> buf) {
      std::lock_guard<std::mutex> lock(m);
      if (free.size() < 64) free.push_back(std::move(buf));
    }
  };
  Pool<uint16_t> u16;
  Pool<SumCount> sums;
  template <class T>
  Pool<T>& pool() {
    if constexpr (std::is_same_v<T, uint16_t>)
      return u16;
    else
      return sums;
  }
};

// Out of core (bricks mapped from a file larger than half the memory limit): the blocks cast since the last release;
// once they pass the budget, their pages leave this process's mapping in one call (the page cache keeps them, and a
// later touch maps them again), so resident memory stays near the budget however large the file.
struct Engine::Residency {
  size_t budget;
  std::mutex m;
  std::vector<size_t> cast;
  size_t bytes = 0;
  void note(const BrickedVolume& bv, size_t b) {
    std::vector<size_t> go;
    {
      std::lock_guard<std::mutex> lock(m);
      cast.push_back(b);
      bytes += bv.block_elems * sizeof(uint16_t);
      if (bytes <= budget) return;
      go.swap(cast);
      bytes = 0;
    }
    std::vector<std::pair<const void*, const void*>> ranges;
    for (size_t k : go) ranges.emplace_back(bv.block(k), bv.block(k) + bv.block_elems);
    release_pages(ranges);
  }
};

namespace {

void check_volume(const Volume& v) {
  check_dims("volume", v.dims, 0, 0);
  if (v.raw.size() != v.voxel_count())
    throw Error("volume",
                "holds " + std::to_string(v.raw.size()) + " voxels, its dims need " + std::to_string(v.voxel_count()));
}

}  // namespace

// The options an engine keeps: the progress callback is the constructor's only (it may point into the caller's frame).
static EngineOptions kept(const EngineOptions& o) {
  EngineOptions k = o;
  k.progress = {};
  return k;
}

void Engine::check_options() {
  check_renderer_options(opt_);
  target_ = simd_target_named(opt_.simd_target);
}

Engine::Engine(Volume&& vol, const EngineOptions& opt) : Engine(vol, opt, true) {}

Engine::Engine(const Volume& vol, const EngineOptions& opt) : Engine(const_cast<Volume&>(vol), opt, false) {}

Engine::Engine(Volume&& part, const PartOf& whole, const EngineOptions& opt) : Engine(part, opt, true, &whole) {}

Engine::Engine(Volume& vol, const EngineOptions& opt, bool consume, const PartOf* part)
    : opt_(kept(opt)), sched_(resolve_schedule(opt)), scratch_(std::make_unique<Scratch>()) {
  check_options();
  check_volume(vol);
  info_ = volume_info(vol);
  if (part && !sched_.bricked) throw Error("part", "a part of a volume needs a bricked level");
  if (!sched_.bricked) {
    plain_ = consume ? std::move(vol) : vol;
    plain_->update_range();
    if (!part) store_by_rule();
    info_ = volume_info(*plain_);
    return;
  }
  BrickSource src = source_of(vol);
  if (consume) src.consume = &vol;  // the only write: a consumed volume's pages are given back
  if (part) src.place = part->place;
  build(src, opt.progress);
  if (consume) std::vector<uint16_t>().swap(vol.raw);
  if (!part) store_by_rule();
  if (part) {
    if (info_.min_raw < part->min_raw || info_.max_raw > part->max_raw || part->min_raw > part->max_raw)
      throw Error("part", "its values " + std::to_string(info_.min_raw) + ".." + std::to_string(info_.max_raw) +
                              " (raw) lie outside the whole volume's range " + std::to_string(part->min_raw) + ".." +
                              std::to_string(part->max_raw));
    info_.dims = part->place.whole_dims;
    info_.min_raw = bricks_.min_raw = part->min_raw;
    info_.max_raw = bricks_.max_raw = part->max_raw;
    if (part->own_axis >= 0) {
      const int a = part->own_axis;
      if (a > 2) throw Error("part", "own_axis must be -1, 0, 1 or 2");
      const int64_t B = bricks_.B, lo = part->own[0], hi = part->own[1], last = info_.dims[size_t(a)] - 1;
      const int64_t first = part->place.origin[size_t(a)], end = first + vol.dims[size_t(a)] - 1;
      if (lo < first || hi > end || lo >= hi || lo % B != 0 || (hi % B != 0 && hi != last))
        throw Error("part", "its own planes " + std::to_string(lo) + ".." + std::to_string(hi) +
                                " must lie within its planes " + std::to_string(first) + ".." + std::to_string(end) +
                                " and start and end on the block grid (or at the last plane)");
      own_axis_ = a;
      own_layers_ = {lo / B, (hi - 1) / B};
    }
  }
}

void Engine::check_projection_part() const {
  if (own_axis_ >= 0 && (bricks_.first[size_t(own_axis_)] != own_layers_[0] ||
                         bricks_.first[size_t(own_axis_)] + bricks_.count[size_t(own_axis_)] - 1 != own_layers_[1]))
    throw Error("part", "a part with planes beyond its own renders volume rendering only");
}

Engine::Engine(const VolumeBuffer& buf, const EngineOptions& opt)
    : opt_(kept(opt)), sched_(resolve_schedule(opt)), scratch_(std::make_unique<Scratch>()) {
  check_options();
  check_buffer(buf);
  if (!sched_.bricked) {
    plain_ = to_volume(buf, opt.memory_limit);
    store_by_rule();
    info_ = volume_info(*plain_);
    return;
  }
  build(source_of(buf), opt.progress);
  info_.dims = buf.dims;
  info_.spacing = buf.spacing;
  info_.type = buf.type == ScalarType::I16 ? ValueType::I16 : ValueType::U16;
  info_.map = buf.map;
  store_by_rule();
}

void Engine::store_by_rule() {
  if (plain_) {
    if (plain_->type == ValueType::I16 && storage_type(plain_->value(plain_->min_raw)) == ValueType::U16)
      make_unsigned(*plain_);
    return;
  }
  if (info_.type != ValueType::I16 || storage_type(int32_t(bricks_.min_raw) - bricks_.bias) != ValueType::U16) return;
  bricks_.make_unsigned();  // a constant shift: the block orders stay
  info_.type = ValueType::U16;
  info_.min_raw = bricks_.min_raw;
  info_.max_raw = bricks_.max_raw;
}

void Engine::build(const BrickSource& src, const std::function<void(double)>& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  bricks_ = BrickedVolume::build(src, sched_.block, opt_.memory_limit, progress);
  order_blocks();
  info_.min_raw = bricks_.min_raw;
  info_.max_raw = bricks_.max_raw;
  brick_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

Engine::Engine(BrickedVolume&& bricks, const VolumeInfo& info, const EngineOptions& opt)
    : opt_(kept(opt)), sched_(resolve_schedule(opt)), info_(info), scratch_(std::make_unique<Scratch>()) {
  opt_.block = sched_.block = bricks.B;
  if (opt_.schedule) opt_.schedule->block = bricks.B;
  check_options();
  if (!sched_.bricked) {
    plain_ = volume_from_bricks(bricks, info);
    if (const MappingWatch* w = bricks.data.watch()) w->check();
    return;
  }
  bricks_ = std::move(bricks);
  order_blocks();
  const size_t limit = opt.memory_limit ? opt.memory_limit : available_memory();
  if (bricks_.data.mapped() && bricks_.data.size() * sizeof(uint16_t) > limit / 2) {
    residency_ = std::make_unique<Residency>();
    residency_->budget = limit / 2;
  }
}

void Engine::note_read(size_t b) const {
  if (residency_) residency_->note(bricks_, b);
}

void Engine::order_blocks() {
  // Block orders do not depend on the view: decreasing max (MIP) and increasing min (MinIP) where skipping,
  // storage order otherwise.
  order_plain_ = bricks_.stored();
  if (sched_.skipping) {
    order_max_ = order_min_ = order_plain_;
    std::stable_sort(order_max_.begin(), order_max_.end(),
                     [&](size_t a, size_t b) { return bricks_.block_max[a] > bricks_.block_max[b]; });
    std::stable_sort(order_min_.begin(), order_min_.end(),
                     [&](size_t a, size_t b) { return bricks_.block_min[a] < bricks_.block_min[b]; });
  }
}

Engine::~Engine() = default;

int Engine::threads() const {
  if (!sched_.bricked) return 1;
  return sched_.threads > 0 ? sched_.threads : tbb::info::default_concurrency();
}

namespace {

// Which blocks of the view may change a pixel, and where each lies, for path P: the traversal's questions of a
// block, asked of the view (ViewQueries); the casting is the path's.
template <class R, class P>
struct Traversal {
  using Acc = typename R::Acc;
  const BrickedVolume& bv;
  const ViewSetup& view;
  ViewQueries q;
  PathContext<R> x;
  P path;
  VolumeRange range;

  Traversal(const BrickedVolume& b, const ViewSetup& v, bool skip, bool simd, SimdTarget target)
      : bv(b),
        view(v),
        q(v, b),
        x(b, q, skip, simd, target, P::kByColumns),
        path(x),
        range{b.min_raw, b.max_raw, b.bias} {}

  BlockPlace place(size_t b) const { return q.place(b); }

  // True when some accumulator of the footprint can be changed by samples within `bound` (early exit; the inner
  // loop runs over contiguous pixels).
  bool footprint_may_change(const BlockPlace& p, const std::vector<Acc>& img, uint16_t bound) const {
    const bool column = P::kByColumns;
    const int n_out = column ? p.c1 - p.c0 + 1 : p.r1 - p.r0 + 1, n_in = column ? p.r1 - p.r0 + 1 : p.c1 - p.c0 + 1;
    for (int i = 0; i < n_out; ++i) {
      const Acc* run = img.data() + (column ? x.pix(p.r0, p.c0 + i) : x.pix(p.r0 + i, p.c0));
      if (any_may_change<R>(bound, run, size_t(n_in))) return true;
    }
    return false;
  }

  // False when block b has no samples in the view or (skipping) cannot change any pixel of its footprint.
  // Skipping reducers only move accumulators toward their bound, so a false answer stays true for the frame.
  bool may_change(size_t b, const BlockPlace& p, const std::vector<Acc>& img) const {
    if (p.empty()) return false;
    if constexpr (R::kSkips) {
      if (!x.skip) return true;
      const uint16_t bound = R::bound(bv.block_min[b], bv.block_max[b]);
      return R::may_change(bound, R::settled(range)) && footprint_may_change(p, img, bound);
    }
    return true;
  }

  // Starts prefetching block b if it may be cast, and says whether it may.
  // Only the planes the view reads where they are long runs (plane axis x or y; blocks store z fastest).
  bool prefetch(size_t b, const BlockPlace& pl, const std::vector<Acc>& img, Prefetcher& pf) const {
    const bool may = may_change(b, pl, img);
    if (!may) {
      pf.start(nullptr, 0);
    } else if (view.perspective || view.sampling == Sampling::Trilinear ||
               view.m == 2) {  // (a perspective place has no k_lo, k_hi)
      pf.start(bv.block(b), bv.block_elems);
    } else {
      const size_t E = size_t(bv.B + 1), planes = size_t(pl.k_hi - pl.k_lo + 1), k0 = size_t(pl.k_lo - pl.o[view.m]);
      if (view.m == 0)
        pf.start(bv.block(b) + k0 * E * E, planes * E * E, 0, 1);
      else
        pf.start(bv.block(b) + k0 * E, planes * E, E * E, E);
    }
    return may;
  }

  // Casts every ray of the image through block b (placed at pl) into img, prefetching with pf as it goes, and
  // counts the samples; false when the block cannot change a pixel.
  bool cast_block(size_t b, const BlockPlace& pl, std::vector<Acc>& img, Prefetcher& pf, uint64_t& samples) const {
    if (!may_change(b, pl, img)) return false;
    uint16_t bound = 0;
    if constexpr (R::kSkips) bound = R::bound(bv.block_min[b], bv.block_max[b]);
    path.cast(pl, bv.block(b), bound, img, pf, samples);
    return true;
  }
};

}  // namespace

/// One render with reducer R and path P: the block queue, the workers, their exchange and the composition.
template <class R, class P>
struct Render {
  using Acc = typename R::Acc;
  // Into out (pixels), or into acc (accumulators) when acc is set.
  static void run(const Engine& e, const ViewSetup& view, int nthreads, uint16_t* out, Acc* acc,
                  RenderCounters* counters, const std::atomic<bool>* cancel) {
    const Schedule& sc = e.sched_;
    const BrickedVolume& bv = e.bricks_;
    const Traversal<R, P> t(bv, view, sc.skipping, sc.simd, e.target_);
    const std::vector<size_t>& order = !t.x.skip ? e.order_plain_ : R::kOp == Op::Min ? e.order_min_ : e.order_max_;
    const size_t nb = order.size(), npix = size_t(view.width) * size_t(view.height);
    auto& pool = e.scratch_->pool<Acc>();
    // One private image per worker (stored by columns on the column path), each filled by its own thread.
    std::vector<std::vector<Acc>> partial(static_cast<size_t>(nthreads));
    std::atomic<size_t> next{0};
    // Halfway through the queue each worker publishes a copy of its image, and takes the others' copies into its
    // own as they appear: a worker's image has seen only its own blocks, so it skips less than a single worker
    // would. Every published value is one the result reaches anyway, so the image does not change. Nobody waits:
    // a copy that is not there yet is taken later. (Only where the reducer allows it and skipping is on; not for
    // images over 16 Mpixels, where the copies' memory matters more.)
    const bool exchange = R::kExchange && sc.exchange && t.x.skip && nthreads > 1 && npix <= (size_t(1) << 24);
    const size_t halfway = exchange ? nb / 2 : nb;
    std::vector<std::vector<Acc>> copies(static_cast<size_t>(nthreads));
    std::vector<std::atomic<bool>> published(static_cast<size_t>(nthreads));  // value-initialised: false
    // A brick file that lost pages while mapped (its reads give zeros from then on): the workers stop, and the render
    // throws below.
    const MappingWatch* watch = bv.data.watch();
    const std::atomic<bool>* lost = watch ? &watch->faulted_flag() : nullptr;
    auto work = [&](int w) {
      std::vector<Acc>& mine = partial[size_t(w)];
      mine = pool.take();
      mine.assign(npix, R::identity());
      Prefetcher pf;
      bool mine_published = false;
      std::vector<char> taken(size_t(nthreads), 0);
      taken[size_t(w)] = 1;
      int to_take = nthreads - 1;
      // The next block's skip test and prefetch run while the current block is cast; a block that failed the
      // test is not tested again.
      bool may = true;
      uint64_t samples = 0, cast = 0, skipped = 0;
      size_t i = next.fetch_add(1), n = 0;
      BlockPlace pl, next_pl;
      if (i < nb) pl = t.place(order[i]);
      for (; i < nb; i = n, pl = next_pl) {
        if (i >= halfway) {
          if (!mine_published) {
            copies[size_t(w)] = pool.take();
            copies[size_t(w)].assign(mine.begin(), mine.end());
            published[size_t(w)].store(true, std::memory_order_release);
            mine_published = true;
          }
          for (int o = 0; to_take > 0 && o < nthreads; ++o)
            if (!taken[size_t(o)] && published[size_t(o)].load(std::memory_order_acquire)) {
              simd_kernels<R>(e.target_).compose(copies[size_t(o)].data(), mine.data(), npix);
              taken[size_t(o)] = 1;
              --to_take;
            }
        }
        n = next.fetch_add(1);
        if (n < nb) next_pl = t.place(order[n]);
        const bool next_may = n < nb && t.prefetch(order[n], next_pl, mine, pf);
        if (may && t.cast_block(order[i], pl, mine, pf, samples)) {
          ++cast;
          if (e.residency_) e.residency_->note(bv, order[i]);
        } else {
          ++skipped;
        }
        pf.finish();
        may = next_may;
        if ((cancel && cancel->load(std::memory_order_relaxed)) || (lost && lost->load(std::memory_order_relaxed))) {
          next.store(nb);
          break;
        }
      }
      if (counters) {
        counters->samples += samples;
        counters->blocks_cast += cast;
        counters->blocks_skipped += skipped;
      }
    };
    if (nthreads == 1)
      work(0);
    else
      run_workers(nthreads, work);
    // Composition of the workers' images (SIMD over contiguous runs for MIP and MinIP) and the reducer's final
    // step, into rows of the result; on the column path by groups of columns, each composed in the column layout
    // and then turned into rows.
    if (lost && lost->load()) {
      for (auto& p : partial) pool.give(std::move(p));
      watch->check();
    }
    if (cancel && cancel->load()) {
      for (auto& p : partial) pool.give(std::move(p));
      throw CancelledError("render", "cancelled");
    }
    const size_t W = size_t(view.width), H = size_t(view.height);
    Acc* first = partial[0].data();
    if (!P::kByColumns) {
      parallel_chunks(0, npix, 16384, nthreads, [&](size_t lo, size_t hi) {
        for (size_t p = 1; p < partial.size(); ++p)
          simd_kernels<R>(e.target_).compose(partial[p].data() + lo, first + lo, hi - lo);
        if (acc)
          std::copy(first + lo, first + hi, acc + lo);
        else
          for (size_t i = lo; i < hi; ++i) out[i] = R::finish(first[i], t.range);
      });
    } else {
      parallel_chunks(0, W, 32, nthreads, [&](size_t c0, size_t c1) {
        for (size_t p = 1; p < partial.size(); ++p)
          simd_kernels<R>(e.target_).compose(partial[p].data() + c0 * H, first + c0 * H, (c1 - c0) * H);
        for (size_t r = 0; r < H; ++r)
          for (size_t c = c0; c < c1; ++c) {
            if (acc)
              acc[r * W + c] = first[c * H + r];
            else
              out[r * W + c] = R::finish(first[c * H + r], t.range);
          }
      });
    }
    for (auto& p : partial) pool.give(std::move(p));
    for (auto& c : copies)
      if (!c.empty()) pool.give(std::move(c));
  }
};

Path Engine::path_for(const ViewSetup& view) const {
  if (!sched_.bricked) return Path::Auto;
  return choose_path(view, sched_, target_, bricks_.B);
}

template <class R>
void Engine::run(const ViewSetup& view, int nthreads, uint16_t* out, typename R::Acc* acc, RenderCounters* counters,
                 const std::atomic<bool>* cancel) const {
  const Path p = path_for(view);
  if (counters) counters->path = p;
  with_path(p, [&](auto tag) {
    Render<R, typename decltype(tag)::template type<R>>::run(*this, view, nthreads, out, acc, counters, cancel);
  });
}

Image Engine::render(const ViewSetup& view, int threads_now) const {
  Image img;
  img.width = view.width;
  img.height = view.height;
  img.type = info_.type;
  img.map = info_.map;
  img.raw.resize(size_t(view.width) * size_t(view.height));
  render_into(view, threads_now, img.raw.data(), nullptr, nullptr);
  return img;
}

void Engine::check_render(const ViewSetup& view, int threads_now) const {
  check_threads(threads_now);
  if (view.dims != info_.dims) throw Error("view", "made for another volume");
}

void Engine::check_file() const {
  if (const MappingWatch* w = bricks_.data.watch()) w->check();
}

void Engine::render_into(const ViewSetup& view, int threads_now, uint16_t* out, RenderCounters* counters,
                         const std::atomic<bool>* cancel) const {
  check_render(view, threads_now);
  check_projection_part();
  if (!sched_.bricked) {
    const Image img = render_reference(*plain_, view);
    std::copy(img.raw.begin(), img.raw.end(), out);
    return;
  }
  // A mapped brick file is checked before the frame (so that a changed one costs no frame) and after it (a change
  // during the frame).
  check_file();
  const int nthreads = threads_now > 0 ? threads_now : threads();
  with_reducer(view.mode, [&](auto r) { run<decltype(r)>(view, nthreads, out, nullptr, counters, cancel); });
  check_file();
}

void Engine::render_partial(const ViewSetup& view, int threads_now, PartialImage& out, RenderCounters* counters,
                            const std::atomic<bool>* cancel) const {
  out.mode = view.mode;
  out.width = view.width;
  out.height = view.height;
  const size_t n = size_t(view.width) * size_t(view.height);
  out.extreme.clear();
  out.sums.clear();
  check_render(view, threads_now);
  check_projection_part();
  if (!sched_.bricked) {
    // The reference level's pixels are its accumulators for MIP and MinIP: a finished pixel composes as well.
    if (view.mode == Mode::Aip) throw Error("engine level", "partial AIP images need a bricked level");
    out.extreme.resize(n);
    render_into(view, threads_now, out.extreme.data(), counters, cancel);
    return;
  }
  check_file();
  const int nthreads = threads_now > 0 ? threads_now : threads();
  with_reducer(view.mode, [&](auto r) {
    using R = decltype(r);
    auto& acc = R::accumulators(out);
    acc.resize(n);
    run<R>(view, nthreads, nullptr, acc.data(), counters, cancel);
  });
  check_file();
}

Image Engine::finish(const PartialImage& p) const {
  Image img;
  img.width = p.width;
  img.height = p.height;
  img.type = info_.type;
  img.map = info_.map;
  const size_t n = size_t(p.width) * size_t(p.height);
  const VolumeRange range{info_.min_raw, info_.max_raw, info_.bias()};
  with_reducer(p.mode, [&](auto r) {
    using R = decltype(r);
    const auto& acc = R::accumulators(p);
    if (acc.size() != n) throw Error("partial image", "holds fewer values than its size needs");
    img.raw.resize(n);
    for (size_t i = 0; i < n; ++i) img.raw[i] = R::finish(acc[i], range);
  });
  return img;
}

}  // namespace mipcast
