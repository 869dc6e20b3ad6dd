#pragma once
// The projection geometry (docs/geometry.md). Defined once here; every engine takes a ViewSetup.
#include <array>
#include <cstdint>

#include "mipcast/volume.hpp"

namespace mipcast {

using Vec3 = std::array<double, 3>;

struct ViewParams {
  double azimuth = 0.0;    // degrees
  double elevation = 0.0;  // degrees
  int width = 0;           // 0: the largest of nx, ny, nz
  int height = 0;
  double zoom = 1.0;
  double pixel_size = 0.0;  // mm; > 0 overrides zoom
};

/// Camera basis: right r, up u, forward f (unit vectors in the volume's physical frame).
struct Camera {
  Vec3 r, u, f;
};

/// sin and cos of an angle in degrees, exact (0, +-1) at multiples of 90.
void sincos_deg(double deg, double& s, double& c);
Camera make_camera(double azimuth_deg, double elevation_deg);

/// Fixed-point positions carry this many fractional bits (in voxel-index units).
inline constexpr int kFracBits = 32;
/// Bits of the fraction used as interpolation weight.
inline constexpr int kWeightBits = 24;

/// Everything an engine needs to sample one view. For pixel (c, r) and plane index_m = k, the continuous
/// index along in-plane axis q[s] is, in fixed point with kFracBits fractional bits,
///   P_s(c, r, k) = E[s] + c * Ec[s] + r * Er[s] + k * D[s]      (exact 64-bit integer arithmetic).
/// A sample is valid when 0 <= P_s <= lim[s] for s = 0, 1.
struct ViewSetup {
  int width = 0, height = 0;
  double pixel = 0.0;  // mm
  Camera cam;
  int m = 0;          // principal axis
  int q[2] = {0, 0};  // in-plane axes, q[0] < q[1]
  int64_t n_m = 0;    // number of planes along m
  int64_t E[2], Ec[2], Er[2], D[2];
  int64_t lim[2];  // (n_q - 1) << kFracBits

  int64_t pos(int s, int64_t c, int64_t r, int64_t k) const { return E[s] + c * Ec[s] + r * Er[s] + k * D[s]; }
};

/// Resolves defaults (image size, pixel size) and builds the fixed-point view; throws Error on bad values.
/// Throws Error naming the option when a view parameter is out of range.
void check_view_params(const ViewParams& p);
ViewSetup make_view(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing, const ViewParams& p);

}  // namespace mipcast
