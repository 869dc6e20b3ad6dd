#include "src/render/view_queries.hpp"

#include <climits>

namespace mipcast {

ViewQueries::ViewQueries(const ViewSetup& v, const BrickedVolume& bv)
    : v_(v),
      B_(bv.B),
      dims_(bv.dims),
      nblocks_(bv.nblocks),
      tri_(v.sampling == Sampling::Trilinear),
      clip_{Clip(v.D[0]), Clip(v.D[1])},
      slab_clip_(v.S.d),
      tri_clip_{Clip(v.tri[0].d), Clip(v.tri[1].d), Clip(v.tri[2].d)},
      tri_slab_clip_(v.tri_slab.d),
      z_step_(tri_ ? RowRange::step_of(v.tri[2].d, v.tri[2].er) : RowRange::step_of(v.D[1], v.Er[1])),
      slab_step_(tri_ ? RowRange::step_of(v.tri_slab.d, v.tri_slab.er) : RowRange::step_of(v.S.d, v.S.er)) {
  for (int a = 0; a < 3; ++a) {
    spacing_[a] = bv.spacing[a];
    C_[a] = double(bv.dims[a] - 1) * bv.spacing[a] / 2.0;
  }
}

BlockPlace ViewQueries::place(size_t b, const IndexBox* floors) const {
  const ViewSetup& view = v_;
  BlockPlace p;
  p.c0 = 0, p.c1 = -1, p.r0 = 0, p.r1 = -1;
  const int64_t bi[3] = {int64_t(b) % nblocks_[0], (int64_t(b) / nblocks_[0]) % nblocks_[1],
                         int64_t(b) / (nblocks_[0] * nblocks_[1])};
  int64_t box_lo[3], box_hi[3];  // the voxels this block's samples may touch, within the view's box
  for (int a = 0; a < 3; ++a) {
    p.o[a] = bi[a] * B_;
    // The last block along an axis also owns the volume's last voxel plane.
    const bool last = bi[a] == nblocks_[a] - 1;
    const int64_t top = last ? dims_[a] - 1 : p.o[a] + B_;
    box_lo[a] = std::max(p.o[a], view.box.lo[a]);
    box_hi[a] = std::min(top, view.box.hi[a]);
    if (box_lo[a] > box_hi[a]) return p;
    p.pk_lo[a] = box_lo[a];
    p.pk_hi[a] = std::min(last ? dims_[a] - 1 : p.o[a] + B_ - 1, view.box.hi[a]);
    p.plo[a] = box_lo[a] << kFracBits;
    p.phi[a] =
        std::min(last ? (dims_[a] - 1) << kFracBits : ((p.o[a] + B_) << kFracBits) - 1, view.box.hi[a] << kFracBits);
    if (floors) {  // only samples whose lower voxel index lies in floors->lo .. floors->hi
      p.pk_lo[a] = std::max(p.pk_lo[a], floors->lo[a]);
      p.pk_hi[a] = std::min(p.pk_hi[a], floors->hi[a]);
      p.plo[a] = std::max(p.plo[a], floors->lo[a] << kFracBits);
      p.phi[a] = std::min(p.phi[a], ((floors->hi[a] + 1) << kFracBits) - 1);
      box_lo[a] = std::max(box_lo[a], floors->lo[a]);
      box_hi[a] = std::min(box_hi[a], floors->hi[a] + 1);
      if (box_lo[a] > box_hi[a] || p.pk_lo[a] > p.pk_hi[a] || p.plo[a] > p.phi[a]) return p;
    }
  }
  if (!view.perspective) {
    p.k_lo = p.pk_lo[view.m];
    p.k_hi = p.pk_hi[view.m];
    if (p.k_lo > p.k_hi) return p;
    for (int s = 0; s < 2; ++s) {
      p.lo[s] = p.plo[view.q[s]];
      p.hi[s] = p.phi[view.q[s]];
      if (p.lo[s] > p.hi[s]) return p;
    }
  }
  // Footprint: the corners of the block's part of the box projected onto the image, widened by a pixel (for a
  // perspective camera, the whole image when a corner is not in front of the eye).
  double cmin = 1e300, cmax = -1e300, rmin = 1e300, rmax = -1e300, fmin = 1e300, fmax = -1e300;
  bool behind = false;  // a corner not in front of the eye
  for (int corner = 0; corner < 8; ++corner) {
    double A = 0, Bu = 0, F = 0;
    for (int a = 0; a < 3; ++a) {
      const double X = double((corner >> a) & 1 ? box_hi[a] : box_lo[a]) * spacing_[a] - C_[a];
      A += X * view.cam.r[a];
      Bu += X * view.cam.u[a];
      F += X * view.cam.f[a];
    }
    fmin = std::min(fmin, F);
    fmax = std::max(fmax, F);
    double scale = 1 / view.pixel;
    if (view.perspective) {
      const double depth = F + view.eye_distance;
      if (depth <= 1e-6 * view.eye_distance) behind = true;
      scale = 1 / (std::max(depth, 1e-6 * view.eye_distance) * view.tan_pixel);
    }
    const double c = A * scale + view.width / 2.0 - 0.5, r = view.height / 2.0 - 0.5 - Bu * scale;
    cmin = std::min(cmin, c);
    cmax = std::max(cmax, c);
    rmin = std::min(rmin, r);
    rmax = std::max(rmax, r);
  }
  if (behind) cmin = rmin = -1e300, cmax = rmax = 1e300;
  p.c0 = int(std::clamp(std::floor(cmin) - 1, 0.0, double(view.width)));
  p.c1 = int(std::clamp(std::ceil(cmax) + 1, -1.0, view.width - 1.0));
  p.r0 = int(std::clamp(std::floor(rmin) - 1, 0.0, double(view.height)));
  p.r1 = int(std::clamp(std::ceil(rmax) + 1, -1.0, view.height - 1.0));
  if (view.has_slab && !p.empty()) {
    if (!view.perspective && !tri_) {
      // The slab distance is linear in (c, r, k): its exact extremes over the footprint and planes are at corners.
      int64_t smin = INT64_MAX, smax = INT64_MIN;
      for (int corner = 0; corner < 8; ++corner) {
        const int64_t d = view.S.at(corner & 1 ? p.c1 : p.c0, corner & 2 ? p.r1 : p.r0, corner & 4 ? p.k_hi : p.k_lo);
        smin = std::min(smin, d);
        smax = std::max(smax, d);
      }
      if (smax < view.slab_lo || smin > view.slab_hi) p.c1 = p.c0 - 1;
      // The planes where some pixel of the footprint has slab samples: S.e + cr + k S.d within the slab for
      // some cr = c S.ec + r S.er of the footprint.
      const int64_t cr[4] = {p.c0 * view.S.ec + p.r0 * view.S.er, p.c1 * view.S.ec + p.r0 * view.S.er,
                             p.c0 * view.S.ec + p.r1 * view.S.er, p.c1 * view.S.ec + p.r1 * view.S.er};
      const auto [crmin, crmax] = std::minmax({cr[0], cr[1], cr[2], cr[3]});
      slab_clip_(view.S.e, view.slab_lo - crmax, view.slab_hi - crmin, p.k_lo, p.k_hi);
      if (p.k_lo > p.k_hi) p.c1 = p.c0 - 1;
    } else {
      // The samples lie in the block's box, whose distances along f span fmin..fmax (a margin for rounding).
      const double margin = 1e-6 * (view.eye_distance + 1) + (tri_ ? view.step : 0.0),
                   lo = std::ldexp(double(view.slab_lo), -kFracBits), hi = std::ldexp(double(view.slab_hi), -kFracBits);
      if (fmax < lo - margin || fmin > hi + margin) p.c1 = p.c0 - 1;
    }
  }
  return p;
}

}  // namespace mipcast
