// Block traversal and scheduling of the fast engine. The geometry comes from ViewSetup (geometry.cpp),
// the sampling from sampling.hpp (scalar) and kernel.cpp (SIMD); this file only decides which samples
// each block takes, in which order blocks run, and on which thread.
#include "mipcast/engine.hpp"

#include <sys/mman.h>
#include <tbb/info.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <numeric>

#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/segment.hpp"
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
  throw Error("--engine: unknown level '" + s + "' (simple, blocked, superscalar, skipping, parallel)");
}

uint16_t cast_scalar(const Segment& s) {
  uint16_t best = 0;
  for (int32_t j = 0; j < s.count; ++j) {
    const int64_t pu = s.p0[0] + j * s.d[0], pv = s.p0[1] + j * s.d[1];
    const int64_t iu = pu >> kFracBits, iv = pv >> kFracBits;
    const uint16_t* p = s.block + iu * s.su + iv * s.sv + int64_t(s.k0 + j) * s.sm;
    best = std::max(best, bilinear(p[0], p[s.su], p[s.sv], p[s.su + s.sv], weight_of(pu), weight_of(pv)));
  }
  return best;
}

ZeroBuffer::ZeroBuffer(size_t elems) : n_(elems) {
  if (elems == 0) return;
  void* p = mmap(nullptr, elems * sizeof(uint16_t), PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (p == MAP_FAILED) throw Error("bricked volume: cannot map " + std::to_string(elems * 2) + " bytes");
  p_ = static_cast<uint16_t*>(p);
}

ZeroBuffer::~ZeroBuffer() {
  if (p_) munmap(p_, n_ * sizeof(uint16_t));
}

namespace {

// Releases the physical pages wholly inside [begin, end) (their contents become zero); the buffer itself
// stays allocated and is freed as usual.
void release_pages(const uint16_t* begin, const uint16_t* end) {
  const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  const uintptr_t a = (uintptr_t(begin) + page - 1) / page * page, b = uintptr_t(end) / page * page;
  if (b > a) madvise(reinterpret_cast<void*>(a), b - a, MADV_DONTNEED);
}

// Asks for the pages of [begin, begin + elems) at once, before they are written: one system call instead
// of a page fault per page, which costs more on a virtual machine (bricking the 512x512x376 phantom:
// 778 ms against 954 here). Pages outside the range (unused parts of edge blocks) stay unallocated. A kernel
// without MADV_POPULATE_WRITE (before Linux 5.14) refuses it, and the pages fault in as before.
void populate(uint16_t* begin, size_t elems) {
#ifdef MADV_POPULATE_WRITE
  const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  const uintptr_t a = uintptr_t(begin) / page * page, b = (uintptr_t(begin + elems) + page - 1) / page * page;
  madvise(reinterpret_cast<void*>(a), b - a, MADV_POPULATE_WRITE);
#else
  (void)begin;
  (void)elems;
#endif
}

}  // namespace

void cast_column_scalar(const ColumnJob& j) {
  for (int32_t r = 0; r < j.rows; ++r) {
    uint16_t best = j.pixels[r];
    if (best >= j.skip_max) continue;
    int64_t pu = j.pu;
    for (int32_t k = 0; k < j.count; ++k, pu += j.du) {
      const uint16_t* p = j.block + (pu >> kFracBits) * j.su + int64_t(j.k0 + k) * j.sm + j.iv[r];
      best = std::max(best, bilinear(p[0], p[j.su], p[1], p[j.su + 1], weight_of(pu), j.wv[r]));
    }
    j.pixels[r] = best;
  }
}

BrickedVolume BrickedVolume::build(const Volume& v, int B, const std::function<void(double)>& progress) {
  return build_impl(const_cast<Volume&>(v), B, false, progress);
}

BrickedVolume BrickedVolume::build_consuming(Volume& v, int B, const std::function<void(double)>& progress) {
  BrickedVolume bv = build_impl(v, B, true, progress);
  std::vector<uint16_t>().swap(v.raw);
  return bv;
}

BrickedVolume BrickedVolume::build_impl(Volume& v, int B, bool consume, const std::function<void(double)>& progress) {
  if (B < 4 || B > 255) throw Error("--block: block size must be in 4..255");
  BrickedVolume bv;
  bv.B = B;
  bv.dims = v.dims;
  bv.min_raw = v.min_raw;
  bv.spacing = v.spacing;
  for (int a = 0; a < 3; ++a) bv.nblocks[a] = std::max<int64_t>(1, (v.dims[a] - 2) / B + 1);  // ceil((n-1)/B)
  const int64_t E = B + 1;
  bv.block_elems = size_t(E * E * E);
  const size_t nb = size_t(bv.nblocks[0] * bv.nblocks[1] * bv.nblocks[2]);
  // Padding after the last block: a neighbour read with weight 0 may reach one row or plane past a block,
  // and the column kernel loads whole vectors of a z line.
  const size_t pad = size_t(2 * E * E + 256);
  const size_t bytes = (nb * bv.block_elems + pad) * sizeof(uint16_t);
  if (bytes > memory_limit())
    throw Error("bricked volume: needs " + std::to_string(bytes) + " bytes, more than the memory limit of " +
                std::to_string(memory_limit()) + " bytes");
  bv.data = ZeroBuffer(nb * bv.block_elems + pad);
  bv.block_max.assign(nb, 0);
  const size_t plane = size_t(v.dims[0] * v.dims[1]);
  // Band by band (z slab, then y): a consumed volume gives back each band's rows once no later band reads
  // them, so the blocks and the rest of the volume never add up to much more than one volume.
  for (int64_t bz = 0; bz < bv.nblocks[2]; ++bz)
    for (int64_t by = 0; by < bv.nblocks[1]; ++by) {
      parallel_for_each(int64_t(0), bv.nblocks[0], [&](int64_t bx) {
        const size_t b = bv.block_index(bx, by, bz);
        const int64_t o[3] = {bx * B, by * B, bz * B};
        const int64_t e[3] = {std::min(E, v.dims[0] - o[0]), std::min(E, v.dims[1] - o[1]),
                              std::min(E, v.dims[2] - o[2])};
        uint16_t* dst = bv.data.data() + b * bv.block_elems;  // z fastest, then y, then x
        populate(dst, size_t(e[0] * E * E));
        uint16_t mx = 0;
        for (int64_t z = 0; z < e[2]; ++z)
          for (int64_t y = 0; y < e[1]; ++y) {
            const uint16_t* src = &v.raw[v.index(o[0], o[1] + y, o[2] + z)];
            uint16_t* d = dst + y * E + z;
            for (int64_t x = 0; x < e[0]; ++x) {
              d[x * E * E] = src[x];
              mx = std::max(mx, src[x]);
            }
          }
        bv.block_max[b] = mx;
      });
      if (progress) progress(double(bz * bv.nblocks[1] + by + 1) / double(bv.nblocks[1] * bv.nblocks[2]));
      if (!consume) continue;
      const int64_t z_end = bz + 1 < bv.nblocks[2] ? (bz + 1) * B : v.dims[2];
      // From the start of each plane, so that a page straddling two bands goes once both are done.
      const int64_t y_end = by + 1 < bv.nblocks[1] ? (by + 1) * B : v.dims[1];
      for (int64_t z = bz * B; z < z_end; ++z)
        release_pages(v.raw.data() + size_t(z) * plane, v.raw.data() + size_t(z) * plane + size_t(y_end * v.dims[0]));
    }
  return bv;
}

Engine::Engine(const Volume& vol, const EngineOptions& opt) : Engine(vol, opt, false) {}

std::unique_ptr<Engine> Engine::consuming(Volume& vol, const EngineOptions& opt) {
  return std::unique_ptr<Engine>(new Engine(vol, opt, true));
}

Engine::Engine(const Volume& vol, const EngineOptions& opt, bool consume) : opt_(opt), type_(vol.type), map_(vol.map) {
  if (opt_.threads < 0 || opt_.threads > 1024) throw Error("--threads: must be in 0..1024");
  if (opt_.level == EngineLevel::Simple) {
    plain_ = &vol;
    return;
  }
  const auto t0 = std::chrono::steady_clock::now();
  bricks_ = consume ? BrickedVolume::build_consuming(const_cast<Volume&>(vol), opt_.block, opt_.progress)
                    : BrickedVolume::build(vol, opt_.block, opt_.progress);
  // Block order does not depend on the view: decreasing max where skipping, storage order otherwise.
  order_.resize(bricks_.block_max.size());
  std::iota(order_.begin(), order_.end(), size_t(0));
  if (opt_.level >= EngineLevel::Skipping)
    std::stable_sort(order_.begin(), order_.end(),
                     [&](size_t a, size_t b) { return bricks_.block_max[a] > bricks_.block_max[b]; });
  brick_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

Engine::~Engine() = default;

int Engine::threads() const {
  if (opt_.level != EngineLevel::Parallel) return 1;
  return opt_.threads > 0 ? opt_.threads : tbb::info::default_concurrency();
}

namespace {

int64_t clamp_i64(double x) { return int64_t(std::clamp(x, -4.0e18, 4.0e18)); }

// Narrows [ka, kb] to the k with lo <= base + k * d <= hi, exactly: a floating-point estimate (with 1 / d
// computed once per view) widened by one on each side, then shrunk with integer checks (the valid k form one
// interval).
struct Clip {
  int64_t d;
  double inv_d;  // 1 / d (unused when d == 0)
  explicit Clip(int64_t step) : d(step), inv_d(step ? 1.0 / double(step) : 0.0) {}
  void operator()(int64_t base, int64_t lo, int64_t hi, int64_t& ka, int64_t& kb) const {
    if (ka > kb) return;
    if (d == 0) {
      if (base < lo || base > hi) kb = ka - 1;
      return;
    }
    double t1 = double(lo - base) * inv_d, t2 = double(hi - base) * inv_d;
    if (d < 0) std::swap(t1, t2);
    ka = std::max(ka, clamp_i64(std::ceil(t1)) - 1);
    kb = std::min(kb, clamp_i64(std::floor(t2)) + 1);
    auto ok = [&](int64_t k) {
      const int64_t p = base + k * d;
      return p >= lo && p <= hi;
    };
    while (ka <= kb && !ok(ka)) ++ka;
    while (kb >= ka && !ok(kb)) --kb;
  }
};

struct Traversal {
  const BrickedVolume& bv;
  const ViewSetup& view;
  bool skip;
  bool simd;
  bool column;  // image columns run along z with fixed u: ColumnJob path, on an image stored by columns

  // Index of pixel (r, c) in the working image: by rows, or by columns on the column path.
  size_t pix(int r, int c) const {
    return column ? size_t(c) * size_t(view.height) + size_t(r) : size_t(r) * size_t(view.width) + size_t(c);
  }
  Vec3 C;
  Vec3 spacing;
  Clip clip[2];

  // The column path: rows have a fixed z position (independent of column and plane), columns a fixed u
  // range of planes.
  void cast_columns(const uint16_t* block, const int32_t* stride, const int64_t* lo, const int64_t* hi, int64_t k_lo,
                    int64_t k_hi, int c0, int c1, int r0, int r1, uint16_t skip_max, Image& img, Prefetcher& pf) const {
    int ra = r1 + 1, rb = r0 - 1;
    for (int r = r0; r <= r1; ++r) {
      const int64_t pv = view.E[1] + r * view.Er[1];
      if (pv >= lo[1] && pv <= hi[1]) ra = std::min(ra, r), rb = std::max(rb, r);
    }
    if (ra > rb) return;
    const int rows = rb - ra + 1;
    std::vector<int32_t> iv(static_cast<size_t>(rows));
    std::vector<float> wv(static_cast<size_t>(rows));
    for (int r = ra; r <= rb; ++r) {
      const int64_t pv = view.E[1] + r * view.Er[1] - lo[1];
      iv[size_t(r - ra)] = int32_t(pv >> kFracBits);
      wv[size_t(r - ra)] = weight_of(pv);
    }
    ColumnJob job;
    job.block = block;
    job.su = stride[view.q[0]];
    job.sm = stride[view.m];
    job.du = view.D[0];
    job.rows = rows;
    job.iv = iv.data();
    job.wv = wv.data();
    job.skip_max = skip_max;
    job.prefetch = &pf;
    for (int c = c0; c <= c1; ++c) {
      job.prefetch_lines = int32_t(pf.remaining() / size_t(c1 - c + 1) + 1);  // this column's share
      int64_t ka = k_lo, kb = k_hi;
      const int64_t base = view.E[0] + c * view.Ec[0];
      clip[0](base, lo[0], hi[0], ka, kb);
      if (ka > kb) continue;
      uint16_t* column_pixels = img.raw.data() + pix(ra, c);  // the image is stored by columns here
      if (skip_max < 65535 && *std::min_element(column_pixels, column_pixels + rows) >= skip_max) continue;
      job.pixels = column_pixels;
      job.pu = base + ka * view.D[0] - lo[0];
      job.k0 = int32_t(ka - k_lo);
      job.count = int32_t(kb - ka + 1);
      simd ? cast_column_simd(job) : cast_column_scalar(job);
    }
  }

  const uint16_t* block(size_t b) const { return bv.data.data() + b * bv.block_elems; }

  // Where block b lies: its voxel range and its pixel footprint.
  struct Place {
    int64_t bi[3], o[3], top[3];
    int c0, c1, r0, r1;
  };
  Place place(size_t b) const {
    Place p;
    p.bi[0] = int64_t(b) % bv.nblocks[0];
    p.bi[1] = (int64_t(b) / bv.nblocks[0]) % bv.nblocks[1];
    p.bi[2] = int64_t(b) / (bv.nblocks[0] * bv.nblocks[1]);
    for (int a = 0; a < 3; ++a) {
      p.o[a] = p.bi[a] * bv.B;
      // The last block along an axis also owns the volume's last voxel plane.
      p.top[a] = p.bi[a] == bv.nblocks[a] - 1 ? bv.dims[a] - 1 : p.o[a] + bv.B;
    }
    // Footprint: the block's corners projected onto the image, widened by a pixel.
    double cmin = 1e300, cmax = -1e300, rmin = 1e300, rmax = -1e300;
    for (int corner = 0; corner < 8; ++corner) {
      double A = 0, Bu = 0;
      for (int a = 0; a < 3; ++a) {
        const double X = double((corner >> a) & 1 ? p.top[a] : p.o[a]) * spacing[a] - C[a];
        A += X * view.cam.r[a];
        Bu += X * view.cam.u[a];
      }
      const double c = A / view.pixel + view.width / 2.0 - 0.5, r = view.height / 2.0 - 0.5 - Bu / view.pixel;
      cmin = std::min(cmin, c);
      cmax = std::max(cmax, c);
      rmin = std::min(rmin, r);
      rmax = std::max(rmax, r);
    }
    p.c0 = int(std::max(0.0, std::floor(cmin) - 1));
    p.c1 = int(std::min(view.width - 1.0, std::ceil(cmax) + 1));
    p.r0 = int(std::max(0.0, std::floor(rmin) - 1));
    p.r1 = int(std::min(view.height - 1.0, std::ceil(rmax) + 1));
    return p;
  }

  // True when some pixel of the footprint is below v (early exit; the inner loop runs over contiguous pixels).
  bool any_below(const Place& p, const Image& img, uint16_t v) const {
    const int n_out = column ? p.c1 - p.c0 + 1 : p.r1 - p.r0 + 1, n_in = column ? p.r1 - p.r0 + 1 : p.c1 - p.c0 + 1;
    for (int i = 0; i < n_out; ++i) {
      const uint16_t* run = img.raw.data() + (column ? pix(p.r0, p.c0 + i) : pix(p.r0 + i, p.c0));
      uint16_t low = 65535;
      for (int j = 0; j < n_in; ++j) low = std::min(low, run[j]);
      if (low < v) return true;
    }
    return false;
  }

  // False when block b cannot raise any pixel: outside the image, or (skipping) its max is <= every pixel
  // of its footprint. Pixels only grow, so a false answer stays true for the rest of the frame.
  bool may_raise(size_t b, const Place& p, const Image& img) const {
    if (p.c0 > p.c1 || p.r0 > p.r1) return false;
    if (!skip) return true;
    const uint16_t bmax = bv.block_max[b];
    return bmax > bv.min_raw && any_below(p, img, bmax);
  }

  // Starts prefetching block b if it may be cast, and says whether it may.
  bool prefetch(size_t b, const Image& img, Prefetcher& pf) const {
    const bool may = may_raise(b, place(b), img);
    pf.start(may ? block(b) : nullptr, may ? bv.block_elems : 0);
    return may;
  }

  // Casts every ray of the image through block b into img, prefetching with pf as it goes.
  void cast_block(size_t b, Image& img, Prefetcher& pf) const {
    const Place pl = place(b);
    if (!may_raise(b, pl, img)) return;
    const int B = bv.B;
    const uint16_t bmax = bv.block_max[b];
    const int64_t *bi = pl.bi, *o = pl.o;
    const int c0 = pl.c0, c1 = pl.c1, r0 = pl.r0, r1 = pl.r1;
    const int m = view.m;
    const int64_t k_lo = o[m], k_hi = bi[m] == bv.nblocks[m] - 1 ? bv.dims[m] - 1 : o[m] + B - 1;
    int64_t lo[2], hi[2];
    for (int s = 0; s < 2; ++s) {
      const int q = view.q[s];
      lo[s] = o[q] << kFracBits;
      hi[s] = bi[q] == bv.nblocks[q] - 1 ? (bv.dims[q] - 1) << kFracBits : ((o[q] + B) << kFracBits) - 1;
    }
    const int64_t E = B + 1;
    const int32_t stride[3] = {int32_t(E * E), int32_t(E), 1};  // z fastest
    const uint16_t* block = bv.data.data() + b * bv.block_elems;
    if (column) {
      cast_columns(block, stride, lo, hi, k_lo, k_hi, c0, c1, r0, r1, skip ? bmax : uint16_t(65535), img, pf);
      return;
    }
    Segment seg;
    seg.block = block;
    seg.su = stride[view.q[0]];
    seg.sv = stride[view.q[1]];
    seg.sm = stride[m];
    seg.d[0] = view.D[0];
    seg.d[1] = view.D[1];
    const size_t rays = size_t(r1 - r0 + 1) * size_t(c1 - c0 + 1);
    const size_t lines_per_ray = pf.remaining() / rays + 1;
    for (int r = r0; r <= r1; ++r) {
      uint16_t* row = img.raw.data() + pix(r, 0);
      for (int c = c0; c <= c1; ++c) {
        pf.step(lines_per_ray);
        if (skip && bmax <= row[c]) continue;
        int64_t ka = k_lo, kb = k_hi;
        int64_t base[2];
        for (int s = 0; s < 2; ++s) {
          base[s] = view.E[s] + c * view.Ec[s] + r * view.Er[s];
          clip[s](base[s], lo[s], hi[s], ka, kb);
        }
        if (ka > kb) continue;
        for (int s = 0; s < 2; ++s) seg.p0[s] = base[s] + ka * view.D[s] - lo[s];
        seg.k0 = int32_t(ka - k_lo);
        seg.count = int32_t(kb - ka + 1);
        const uint16_t v = simd ? cast_simd(seg) : cast_scalar(seg);
        row[c] = std::max(row[c], v);
      }
    }
  }
};

}  // namespace

std::vector<uint16_t> Engine::take_scratch() const {
  std::lock_guard<std::mutex> lock(scratch_mutex_);
  if (scratch_.empty()) return {};
  std::vector<uint16_t> buf = std::move(scratch_.back());
  scratch_.pop_back();
  return buf;
}

void Engine::give_scratch(std::vector<uint16_t> buf) const {
  std::lock_guard<std::mutex> lock(scratch_mutex_);
  if (scratch_.size() < 64) scratch_.push_back(std::move(buf));
}

Image Engine::render(const ViewSetup& view, int threads_now) const {
  if (threads_now < 0 || threads_now > 1024) throw Error("render: threads must be in 0..1024");
  if (opt_.level == EngineLevel::Simple) return render_reference(*plain_, view);
  Image img;
  img.width = view.width;
  img.height = view.height;
  img.type = type_;
  img.map = map_;
  // Rotations about z (elevation 0): image columns run along z at a fixed u, rows at a fixed z.
  const bool column =
      opt_.level >= EngineLevel::Superscalar && view.q[1] == 2 && view.D[1] == 0 && view.Ec[1] == 0 && view.Er[0] == 0;
  Traversal t{bricks_, view, opt_.level >= EngineLevel::Skipping, opt_.level >= EngineLevel::Superscalar, column,
              {},      {},   {Clip(view.D[0]), Clip(view.D[1])}};
  for (int a = 0; a < 3; ++a) {  // index -> mm, for projecting block corners
    t.spacing[a] = bricks_.spacing[a];
    t.C[a] = (bricks_.dims[a] - 1) * bricks_.spacing[a] / 2.0;
  }
  const size_t nb = order_.size(), npix = size_t(view.width) * size_t(view.height);
  const int nthreads = threads_now > 0 && opt_.level == EngineLevel::Parallel ? threads_now : threads();
  // One private image per worker (stored by columns on the column path), each filled by its own thread.
  std::vector<Image> partial(static_cast<size_t>(nthreads), img);
  std::atomic<size_t> next{0};
  // Halfway through the queue each worker publishes a copy of its image, and takes the others' copies into its
  // own as they appear: a worker's image has seen only its own blocks, so it skips less than a single worker
  // (LIDC: 5% more samples at 2 threads without this, 1% with). Every published value is one the result
  // reaches anyway, so the image does not change. Nobody waits: a copy that is not there yet is taken later.
  // (The copies cost one more image per worker: not for images over 16 Mpixels, where memory matters more.)
  const size_t halfway = nthreads > 1 && npix <= (size_t(1) << 24) ? nb / 2 : nb;
  std::vector<std::vector<uint16_t>> copies(static_cast<size_t>(nthreads));
  std::vector<std::atomic<bool>> published(static_cast<size_t>(nthreads));  // value-initialised: false
  auto work = [&](int w) {
    Image& mine = partial[size_t(w)];
    mine.raw = take_scratch();
    mine.raw.assign(npix, bricks_.min_raw);
    Prefetcher pf;
    bool mine_published = false;
    std::vector<char> taken(size_t(nthreads), 0);
    taken[size_t(w)] = 1;
    int to_take = nthreads - 1;
    // The next block's skip test and prefetch run while the current block is cast; a block that failed the
    // test is not tested again (pixels only grow).
    bool may = true;
    for (size_t i = next.fetch_add(1), n = 0; i < nb; i = n) {
      if (i >= halfway) {
        if (!mine_published) {
          copies[size_t(w)] = take_scratch();
          copies[size_t(w)].assign(mine.raw.begin(), mine.raw.end());
          published[size_t(w)].store(true, std::memory_order_release);
          mine_published = true;
        }
        for (int o = 0; to_take > 0 && o < nthreads; ++o)
          if (!taken[size_t(o)] && published[size_t(o)].load(std::memory_order_acquire)) {
            max_into(copies[size_t(o)].data(), mine.raw.data(), npix);
            taken[size_t(o)] = 1;
            --to_take;
          }
      }
      n = next.fetch_add(1);
      const bool next_may = n < nb && t.prefetch(order_[n], mine, pf);
      if (may) t.cast_block(order_[i], mine, pf);
      pf.finish();
      may = next_may;
    }
  };
  if (nthreads == 1)
    work(0);
  else
    run_workers(nthreads, work);
  // Max-composition of the workers' images (SIMD over contiguous runs), into rows of the result; on the
  // column path by groups of columns, each composed in the column layout and then turned into rows.
  img.raw.resize(npix);
  const size_t W = size_t(view.width), H = size_t(view.height);
  if (!column) {
    parallel_chunks(0, npix, 16384, nthreads, [&](size_t lo, size_t hi) {
      std::copy(partial[0].raw.begin() + ptrdiff_t(lo), partial[0].raw.begin() + ptrdiff_t(hi),
                img.raw.begin() + ptrdiff_t(lo));
      for (size_t p = 1; p < partial.size(); ++p) max_into(partial[p].raw.data() + lo, img.raw.data() + lo, hi - lo);
    });
  } else {
    parallel_chunks(0, W, 32, nthreads, [&](size_t c0, size_t c1) {
      uint16_t* first = partial[0].raw.data();
      for (size_t p = 1; p < partial.size(); ++p)
        max_into(partial[p].raw.data() + c0 * H, first + c0 * H, (c1 - c0) * H);
      for (size_t r = 0; r < H; ++r)
        for (size_t c = c0; c < c1; ++c) img.raw[r * W + c] = first[c * H + r];
    });
  }
  for (Image& p : partial) give_scratch(std::move(p.raw));
  for (auto& c : copies)
    if (!c.empty()) give_scratch(std::move(c));
  return img;
}

}  // namespace mipcast
