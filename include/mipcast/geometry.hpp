#pragma once
// The projection geometry (docs/geometry.md). Defined once here; every engine takes a ViewSetup.
#include <array>
#include <cstdint>
#include <string>

#include "mipcast/export.hpp"
#include "mipcast/projection.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

using Vec3 = std::array<double, 3>;

/// A box of voxel indices, inclusive on both ends: lo[a] <= index_a <= hi[a].
struct IndexBox {
  std::array<int64_t, 3> lo{0, 0, 0}, hi{0, 0, 0};
};

/// How a ray is sampled (docs/geometry.md).
enum class Sampling {
  Cell,       // on the voxel planes of the ray's principal axis, bilinear in the plane (the default)
  Trilinear,  // at equal steps of (smallest voxel spacing) / oversample along the ray, trilinear
};
const char* sampling_name(Sampling s);  // "cell", "trilinear"
/// Parses a sampling name; throws Error naming the sampling when it is unknown.
Sampling parse_sampling(const std::string& s);
inline constexpr int kMaxOversample = 64;

struct ViewParams {
  double azimuth = 0.0;    // degrees
  double elevation = 0.0;  // degrees
  int width = 0;           // 0: the largest of nx, ny, nz
  int height = 0;
  double zoom = 1.0;
  bool zoom_fit = false;    // the volume's projection for this view fills the image (instead of zoom)
  double pixel_size = 0.0;  // mm; > 0 overrides zoom
  Mode mode = Mode::Mip;
  bool crop = false;  // only samples inside crop_box count
  IndexBox crop_box;
  double slab = 0.0;         // mm; > 0: only samples within +-slab/2 of the plane through the centre (+ offset) count
  double slab_offset = 0.0;  // mm along the view direction f
  double perspective = 0.0;  // degrees: > 0 is a perspective camera with this field of view (across max(W, H))
  double distance = 0.0;     // mm from the volume centre to the eye (0: the bounding sphere fills the view)
  Sampling sampling = Sampling::Cell;
  int oversample = 1;  // trilinear sampling: samples per smallest voxel spacing, 1..kMaxOversample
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

/// A quantity linear in pixel and plane, in fixed point with kFracBits fractional bits:
///   L(c, r, k) = e + c * ec + r * er + k * d      (exact 64-bit integer arithmetic).
struct Linear {
  int64_t e = 0, ec = 0, er = 0, d = 0;
  int64_t at(int64_t c, int64_t r, int64_t k) const { return e + c * ec + r * er + k * d; }
};

/// One pixel's ray in index space: on plane index_m = k (k_lo <= k <= k_hi) the continuous in-plane index along
/// q[s] is P_s(k) = E[s] + k D[s] in fixed point; the sample exists when lo[s] <= P_s <= hi[s], and, where set,
/// the slab distance S(k) = slab_e + k slab_d lies in [slab_lo, slab_hi] and (perspective) the distance from the
/// eye along the ray F(k) = front_e + k front_d is >= 0.
struct Ray {
  bool empty = false;  // no sample at all (a perspective ray whose positions would not fit in fixed point)
  int m = 0, q[2] = {0, 1};
  int64_t E[2] = {0, 0}, D[2] = {0, 0};
  int64_t k_lo = 0, k_hi = -1, lo[2] = {0, 0}, hi[2] = {0, 0};
  bool has_slab = false, has_front = false;
  int64_t slab_e = 0, slab_d = 0, slab_lo = 0, slab_hi = 0;
  int64_t front_e = 0, front_d = 0;
  int64_t pos(int s, int64_t k) const { return E[s] + k * D[s]; }
  bool exists(int64_t k) const {
    if (empty || k < k_lo || k > k_hi) return false;
    for (int s = 0; s < 2; ++s)
      if (pos(s, k) < lo[s] || pos(s, k) > hi[s]) return false;
    if (has_slab && (slab_e + k * slab_d < slab_lo || slab_e + k * slab_d > slab_hi)) return false;
    if (has_front && front_e + k * front_d < 0) return false;
    return true;
  }
};

/// One pixel's ray for trilinear sampling: sample j (0 <= j < count) lies at the continuous index
/// P_a(j) = E[a] + j D[a] along each axis a (fixed point); it exists when lo[a] <= P_a <= hi[a] for a = 0, 1, 2 and,
/// where set, the slab distance slab_e + j slab_d lies in [slab_lo, slab_hi].
struct TriRay {
  bool empty = false;  // no sample at all (a perspective ray whose positions would not fit in fixed point)
  int64_t E[3] = {0, 0, 0}, D[3] = {0, 0, 0};
  int64_t count = 0, lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
  bool has_slab = false;
  int64_t slab_e = 0, slab_d = 0, slab_lo = 0, slab_hi = 0;
  int64_t pos(int a, int64_t j) const { return E[a] + j * D[a]; }
  bool exists(int64_t j) const {
    if (empty || j < 0 || j >= count) return false;
    for (int a = 0; a < 3; ++a)
      if (pos(a, j) < lo[a] || pos(a, j) > hi[a]) return false;
    if (has_slab && (slab_e + j * slab_d < slab_lo || slab_e + j * slab_d > slab_hi)) return false;
    return true;
  }
};

/// Everything an engine needs to sample one view; it also says which samples exist. For pixel (c, r) and
/// plane index_m = k, the continuous index along in-plane axis q[s] is P_s(c, r, k) = E[s] + c Ec[s] + r Er[s]
/// + k D[s] in fixed point (docs/geometry.md). Sample (c, r, k) exists when
///   k_lo <= k <= k_hi,   lo[s] <= P_s <= hi[s] (s = 0, 1),   and, with a slab, slab_lo <= S(c, r, k) <= slab_hi,
/// where S is the signed distance along f from the slab's centre plane (mm, fixed point).
struct ViewSetup {
  int width = 0, height = 0;
  double pixel = 0.0;  // mm
  Camera cam;
  Mode mode = Mode::Mip;
  int m = 0;          // principal axis
  int q[2] = {0, 0};  // in-plane axes, q[0] < q[1]
  int64_t n_m = 0;    // number of planes along m
  int64_t E[2], Ec[2], Er[2], D[2];
  // The samples that exist (crop box and volume bounds).
  IndexBox box;  // voxels that may be sampled: the volume, or the crop box
  int64_t k_lo = 0, k_hi = 0;
  int64_t lo[2] = {0, 0}, hi[2] = {0, 0};
  bool has_slab = false;
  Linear S;  // distance along f from the slab's centre plane, mm in fixed point
  int64_t slab_lo = 0, slab_hi = 0;

  // Perspective camera (docs/geometry.md): each ray has its own direction and principal axis; the linear
  // coefficients above then describe nothing, and engines ask ray(c, r).
  bool perspective = false;
  Vec3 eye{};               // mm, volume frame
  double eye_distance = 0;  // mm from the centre
  double tan_pixel = 0;     // image-plane step per pixel at unit distance
  std::array<int64_t, 3> dims{};
  Vec3 spacing{}, C{};  // voxel spacing, and the centre offset of docs/geometry.md

  // Trilinear sampling (docs/geometry.md): samples `step` mm apart along each ray. A parallel view's sample j of
  // pixel (c, r) lies at index tri[a].at(c, r, j) along axis a, at distance tri_slab.at(c, r, j) along f from the
  // slab's centre plane; j < tri_count. (A perspective view: tri_ray.)
  Sampling sampling = Sampling::Cell;
  int oversample = 1;
  double step = 0;  // mm
  int64_t tri_count = 0;
  Linear tri[3], tri_slab;

  int64_t pos(int s, int64_t c, int64_t r, int64_t k) const { return E[s] + c * Ec[s] + r * Er[s] + k * D[s]; }
  /// The ray of pixel (c, r), for every camera (for a parallel view, from the linear coefficients above).
  Ray ray(int c, int r) const;
  /// The trilinear samples of pixel (c, r), for every camera.
  TriRay tri_ray(int c, int r) const;
};

/// Throws Error naming the view parameter when one is out of range or would go unused without its companion (a slab
/// offset without a slab, ...: docs/api.md); the dims-independent checks.
void check_view_params(const ViewParams& p);
/// Resolves defaults (image size, pixel size) and builds the fixed-point view; throws Error on bad values
/// (including a crop box outside the volume).
ViewSetup make_view(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing, const ViewParams& p);

MIPCAST_API_END
}  // namespace mipcast
