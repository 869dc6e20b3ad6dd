#pragma once
// Internal: which path serves a view (docs/architecture.md, docs/performance.md). Each path is one unit in
// src/render/paths/; this is the one place that knows them all.
#include <string>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/schedule.hpp"
#include "src/render/paths/column.hpp"
#include "src/render/paths/planar.hpp"
#include "src/render/paths/rays.hpp"
#include "src/render/paths/steep.hpp"
#include "src/render/paths/tilted.hpp"
#include "src/render/paths/tri_column.hpp"
#include "src/render/paths/trilinear.hpp"
#include "src/render/segment.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Why `path` cannot serve `view` with `schedule` and blocks of edge `block`; "" when it can.
std::string path_refusal(Path path, const ViewSetup& view, const Schedule& schedule, int block);

/// The path that renders `view`: the schedule's when it names one (Error naming the path when that one cannot serve
/// the view), else the fastest for the view's family:
///   perspective cell views: rays; trilinear views: tri-column (parallel, vertical sample planes, rows enough for the
///   kernel's window, SIMD), else trilinear; parallel cell views with SIMD: column (rotations about z at elevation
///   0), tilted (principal axis x or y, rows enough for the kernel's window), steep (principal axis z, not straight
///   along z, blocks of edge 7 or more, a target with steep kernels); else planar.
Path choose_path(const ViewSetup& view, const Schedule& schedule, SimdTarget target, int block);

/// Calls f with the path unit template of `p` (not Auto), as a tag: f(PathTag<ColumnPath>{}) and so on.
template <template <class> class P>
struct PathTag {
  template <class R>
  using type = P<R>;
};
template <class F>
decltype(auto) with_path(Path p, F&& f) {
  switch (p) {
    case Path::Column:
      return f(PathTag<ColumnPath>{});
    case Path::Tilted:
      return f(PathTag<TiltedPath>{});
    case Path::Steep:
      return f(PathTag<SteepPath>{});
    case Path::Rays:
      return f(PathTag<RaysPath>{});
    case Path::TriColumn:
      return f(PathTag<TriColumnPath>{});
    case Path::Trilinear:
      return f(PathTag<TrilinearPath>{});
    case Path::Auto:
    case Path::Planar:
      break;
  }
  return f(PathTag<PlanarPath>{});
}

MIPCAST_INTERNAL_END
}  // namespace mipcast
