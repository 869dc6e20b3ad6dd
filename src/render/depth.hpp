#pragma once
// What the depth reference and the engine's depth pass share (docs/geometry.md, "Depth").
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "mipcast/depth.hpp"
#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/projection.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// A fixed-point position (kFracBits) as a continuous voxel index.
inline double fixed_to_index(int64_t pos) { return double(pos) / double(int64_t(1) << kFracBits); }

/// The continuous voxel index of a cell sample: plane k along m, fixed-point positions pu, pv along qu, qv.
inline void cell_index(int m, int qu, int qv, int64_t k, int64_t pu, int64_t pv, double* idx) {
  idx[m] = double(k);
  idx[qu] = fixed_to_index(pu);
  idx[qv] = fixed_to_index(pv);
}

/// viewer_distance with what it derives from the view computed once (the same operations, so the same bits).
class ViewerDistance {
 public:
  explicit ViewerDistance(const ViewSetup& view) : view_(view) {
    R_ = std::sqrt(view.C[0] * view.C[0] + view.C[1] * view.C[1] + view.C[2] * view.C[2]);
    double e = 0;
    for (int a = 0; a < 3; ++a) e += view.eye[size_t(a)] * view.eye[size_t(a)];
    eye_ = std::sqrt(e) - R_;
  }
  double radius() const { return R_; }
  double operator()(const double* idx) const {
    double x[3];
    for (int a = 0; a < 3; ++a) x[a] = idx[a] * view_.spacing[size_t(a)] - view_.C[size_t(a)];
    if (!view_.perspective) return x[0] * view_.cam.f[0] + x[1] * view_.cam.f[1] + x[2] * view_.cam.f[2] + R_;
    double d = 0;
    for (int a = 0; a < 3; ++a) {
      const double t = x[a] - view_.eye[size_t(a)];
      d += t * t;
    }
    return std::sqrt(d) - eye_;
  }

 private:
  const ViewSetup& view_;
  double R_ = 0, eye_ = 0;
};

/// The depth cue's weight at `mm` from the viewer for a bounding sphere of diameter D (depth_cue_weight).
inline double cue_weight(double mm, double D, double strength) { return 1.0 - strength * std::clamp(mm / D, 0.0, 1.0); }

/// Throws Error naming "mode" unless the mode is MIP or MinIP.
void check_depth_mode(Mode m);

MIPCAST_INTERNAL_END
}  // namespace mipcast
