// The depth of a projection (docs/geometry.md, "Depth"): the definition and its transcription.
#include "mipcast/depth.hpp"

#include <cmath>
#include <limits>

#include "mipcast/error.hpp"
#include "mipcast/sampling.hpp"
#include "src/render/depth.hpp"
#include "src/render/ordered_samples.hpp"

namespace mipcast {

double viewer_distance(const ViewSetup& view, const double* idx) { return ViewerDistance(view)(idx); }

void check_depth_mode(Mode m) {
  if (m != Mode::Mip && m != Mode::MinIp)
    throw Error("mode",
                std::string("depth: ") + mode_name(m) + " has no sample of its own per pixel (mip and minip do)");
}

DepthImage render_depth_reference(const Volume& vol, const ViewSetup& view) {
  if (view.dims != vol.dims) throw Error("view", "made for another volume");
  check_depth_mode(view.mode);
  const bool max = view.mode == Mode::Mip;
  DepthImage out;
  out.width = view.width;
  out.height = view.height;
  out.mm.assign(size_t(view.width) * size_t(view.height), std::numeric_limits<float>::quiet_NaN());
  for (int r = 0; r < view.height; ++r)
    for (int c = 0; c < view.width; ++c) {
      // The first sample front to back with the ray's extreme value: a later one replaces it only when strictly
      // beyond it.
      bool any = false;
      uint16_t best = 0;
      double idx[3] = {0, 0, 0};
      const auto take = [&](uint16_t v, const double* at) {
        if (any && !(max ? v > best : v < best)) return;
        any = true;
        best = v;
        for (int a = 0; a < 3; ++a) idx[a] = at[a];
      };
      if (view.sampling == Sampling::Trilinear) {
        for_each_tri_sample(vol, view.tri_ray(c, r), [&](const TriSample& s) {
          double at[3];
          for (int a = 0; a < 3; ++a) at[a] = fixed_to_index(s.pos[a]);
          take(s.value, at);
          return true;
        });
      } else {
        for_each_cell_sample(vol, view, view.ray(c, r), c, r, [&](const CellSample& s) {
          double at[3];
          cell_index(s.m, s.qu, s.qv, s.k, s.pu, s.pv, at);
          take(s.value, at);
          return true;
        });
      }
      if (any) out.mm[size_t(r) * size_t(view.width) + size_t(c)] = float(viewer_distance(view, idx));
    }
  return out;
}

}  // namespace mipcast
