#pragma once
// Internal: what a view answers about blocks (docs/architecture.md). Which of the view's samples lie in a block,
// which planes of a ray or an image column lie within bounds, which rows of a column have a sample on a plane, and
// where a block lands in the image. Every path asks these instead of deriving them.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "src/render/bricks.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Narrows [ka, kb] to the k with lo <= base + k * d <= hi, exactly (the valid k form one interval): a
/// floating-point estimate (1 / d computed once) widened by one on each side, then shrunk with integer checks.
struct Clip {
  int64_t d = 0;
  double inv_d = 0;  // 1 / d (unused when d == 0)
  Clip() = default;
  explicit Clip(int64_t step) : d(step), inv_d(step ? 1.0 / double(step) : 0.0) {}
  void operator()(int64_t base, int64_t lo, int64_t hi, int64_t& ka, int64_t& kb) const {
    if (ka > kb) return;
    if (d == 0) {
      if (base < lo || base > hi) kb = ka - 1;
      return;
    }
    auto clamp_i64 = [](double x) { return int64_t(std::clamp(x, -4.0e18, 4.0e18)); };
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

/// The rows r of an image column whose value base + k dk + r dr lies in [lo, hi], plane after plane (k, k + 1, ...):
/// exact integer bounds ceil((lo - B) / dr) and floor((hi - B) / dr) (for dr > 0; mirrored for dr < 0), kept as
/// quotient and remainder and advanced by the step's quotient and remainder, so a plane costs a few additions.
class RowRange {
 public:
  /// What depends only on dk and dr (a division), shared by the columns of a view.
  struct Step {
    bool flat = true;
    int64_t dk = 0, dr = 0, d = 1, sq = 0, sr = 0;
  };
  static Step step_of(int64_t dk, int64_t dr) {
    Step s;
    s.flat = dr == 0;
    s.dk = dk, s.dr = dr;
    if (s.flat) return s;
    s.d = dr > 0 ? dr : -dr;
    divide(dr > 0 ? -dk : dk, s.d, s.sq, s.sr);
    return s;
  }
  RowRange(int64_t base, int64_t dk, int64_t dr, int64_t lo, int64_t hi) : RowRange(step_of(dk, dr), base, lo, hi) {}
  RowRange(const Step& s, int64_t base, int64_t lo, int64_t hi) {
    flat_ = s.flat;
    if (flat_) {
      base_ = base, dk_ = s.dk, lo_ = lo, hi_ = hi;
      return;
    }
    d_ = s.d, sq_ = s.sq, sr_ = s.sr;
    // dr > 0: lo - B <= r dr <= hi - B; dr < 0: B - hi <= r |dr| <= B - lo. B moves by dk per plane.
    divide(s.dr > 0 ? lo - base : base - hi, d_, qa_, ra_);
    divide(s.dr > 0 ? hi - base : base - lo, d_, qb_, rb_);
  }
  /// The rows of the current plane within [a, b] (empty: a > b).
  void clamp(int64_t& a, int64_t& b) const {
    if (flat_) {
      const int64_t v = base_ + k_ * dk_;
      if (v < lo_ || v > hi_) b = a - 1;
      return;
    }
    a = std::max(a, qa_ + (ra_ > 0 ? 1 : 0));
    b = std::min(b, qb_);
  }
  void next() {
    ++k_;
    if (flat_) return;
    step(qa_, ra_);
    step(qb_, rb_);
  }

 private:
  static void divide(int64_t n, int64_t d, int64_t& q, int64_t& r) {  // n = q d + r, 0 <= r < d
    q = n / d;
    r = n - q * d;
    if (r < 0) r += d, --q;
  }
  void step(int64_t& q, int64_t& r) const {
    q += sq_;
    r += sr_;
    if (r >= d_) r -= d_, ++q;
  }
  bool flat_ = false;
  int64_t d_ = 1, qa_ = 0, ra_ = 0, qb_ = 0, rb_ = 0, sq_ = 0, sr_ = 0;
  int64_t base_ = 0, dk_ = 0, lo_ = 0, hi_ = 0, k_ = 0;
};

/// Where block b's samples lie: along each axis its planes pk_lo..pk_hi and its in-plane fixed-point bounds
/// plo..phi (all within the view's sample set); for a parallel view's principal axis m and in-plane axes q, k_lo..k_hi
/// and lo..hi; and its pixel footprint c0..c1, r0..r1 (empty: c0 > c1 or r0 > r1, no sample of the view).
struct BlockPlace {
  int64_t o[3];  // the block's first voxel
  int64_t pk_lo[3], pk_hi[3], plo[3], phi[3];
  int64_t k_lo, k_hi, lo[2], hi[2];
  int c0, c1, r0, r1;
  bool empty() const { return c0 > c1 || r0 > r1; }
};

/// One view's answers for the blocks of one bricked volume (docs/architecture.md). Cheap queries are inline: the
/// paths ask them per ray or per column.
class ViewQueries {
 public:
  ViewQueries(const ViewSetup& v, const BrickedVolume& bv);
  const ViewSetup& view() const { return v_; }

  /// Block b's place in the view; with `floors`, of only its samples whose lower voxel index along each axis (the
  /// plane, for the principal axis of cell sampling) lies in floors->lo .. floors->hi.
  BlockPlace place(size_t b, const IndexBox* floors = nullptr) const;

  /// Parallel cell views: narrows [ka, kb] to the planes where pixel (c, r) has samples within the in-plane
  /// bounds lo..hi (and the slab).
  void ray_planes(int c, int r, const int64_t* lo, const int64_t* hi, int64_t& ka, int64_t& kb) const {
    for (int s = 0; s < 2; ++s) clip_[s](v_.E[s] + c * v_.Ec[s] + r * v_.Er[s], lo[s], hi[s], ka, kb);
    if (v_.has_slab) slab_planes(v_.S.e + c * v_.S.ec + r * v_.S.er, ka, kb);
  }
  /// Parallel cell views whose rows keep their u position (Er[0] == 0): narrows [ka, kb] to the planes where image
  /// column c's u lies within lo..hi.
  void column_planes(int c, int64_t lo, int64_t hi, int64_t& ka, int64_t& kb) const {
    clip_[0](v_.E[0] + c * v_.Ec[0], lo, hi, ka, kb);
  }
  /// Parallel cell views: narrows [ka, kb] to the planes whose slab distance at `at` (its value on plane 0) lies
  /// within the slab.
  void slab_planes(int64_t at, int64_t& ka, int64_t& kb) const { slab_clip_(at, v_.slab_lo, v_.slab_hi, ka, kb); }
  /// Parallel views by image columns: the rows with a sample on each plane (or trilinear sample) from the one where
  /// the column's z (the second in-plane axis) is `at`, within z bounds lo..hi, and within the slab from its
  /// distance `slab_at` there.
  RowRange rows_in_block(int64_t at, int64_t lo, int64_t hi) const { return RowRange(z_step_, at, lo, hi); }
  RowRange rows_in_slab(int64_t slab_at) const { return RowRange(slab_step_, slab_at, v_.slab_lo, v_.slab_hi); }
  /// Parallel cell views by image rows: the columns of a row whose in-plane position along q[s] lies within lo..hi,
  /// plane after plane from the one where it is `at` at the row's first column; the same within the slab from its
  /// distance `slab_at` there.
  RowRange columns_in_block(int s, int64_t at, int64_t lo, int64_t hi) const {
    return RowRange(at, v_.D[s], v_.Ec[s], lo, hi);
  }
  RowRange columns_in_slab(int64_t slab_at) const { return RowRange(slab_at, v_.S.d, v_.S.ec, v_.slab_lo, v_.slab_hi); }
  /// Trilinear views: narrows [ja, jb] to the samples of `ray` within the fixed-point bounds plo..phi along each
  /// axis (and its slab).
  void tri_ray_samples(const TriRay& ray, const int64_t* plo, const int64_t* phi, int64_t& ja, int64_t& jb) const {
    for (int a = 0; a < 3; ++a) {
      if (v_.perspective)
        Clip(ray.D[a])(ray.E[a], plo[a], phi[a], ja, jb);
      else
        tri_clip_[a](ray.E[a], plo[a], phi[a], ja, jb);
    }
    if (ray.has_slab) {
      if (v_.perspective)
        Clip(ray.slab_d)(ray.slab_e, ray.slab_lo, ray.slab_hi, ja, jb);
      else
        tri_slab_clip_(ray.slab_e, ray.slab_lo, ray.slab_hi, ja, jb);
    }
  }
  /// Parallel trilinear views with vertical sample planes: narrows [ja, jb] to image column c's samples within the
  /// x and y bounds plo..phi.
  void tri_column_samples(int c, const int64_t* plo, const int64_t* phi, int64_t& ja, int64_t& jb) const {
    for (int a = 0; a < 2; ++a) tri_clip_[a](v_.tri[a].e + c * v_.tri[a].ec, plo[a], phi[a], ja, jb);
  }
  /// Narrows [ka, kb] to the planes where `ray` (any camera) has samples within the bounds plo..phi, its slab and
  /// in front of the eye.
  static void ray_samples(const Ray& ray, const int64_t* plo, const int64_t* phi, int64_t& ka, int64_t& kb) {
    for (int s = 0; s < 2; ++s) Clip(ray.D[s])(ray.E[s], plo[ray.q[s]], phi[ray.q[s]], ka, kb);
    if (ray.has_slab) Clip(ray.slab_d)(ray.slab_e, ray.slab_lo, ray.slab_hi, ka, kb);
    Clip(ray.front_d)(ray.front_e, 0, int64_t(1) << 61, ka, kb);
  }

 private:
  const ViewSetup& v_;
  int B_;
  std::array<int64_t, 3> dims_, nblocks_;
  double spacing_[3], C_[3];  // index -> mm, for projecting block corners
  bool tri_;
  Clip clip_[2], slab_clip_, tri_clip_[3], tri_slab_clip_;
  RowRange::Step z_step_, slab_step_;
};

MIPCAST_INTERNAL_END
}  // namespace mipcast
