#include "src/render/paths.hpp"

#include <algorithm>

#include "mipcast/error.hpp"

namespace mipcast {

namespace {

constexpr Path kPaths[] = {Path::Column, Path::Tilted,    Path::Steep,    Path::Planar,
                           Path::Rays,   Path::TriColumn, Path::Trilinear};

// Enough rows per group for the column kernels' window to pay (else the per-ray paths are faster).
bool group_pays(SimdTarget t, int64_t dv_row) {
  return rows_per_tilt_group(t, dv_row) >= std::max(2, column_lanes(t) / 4);
}

}  // namespace

const char* path_name(Path p) {
  switch (p) {
    case Path::Auto:
      return "auto";
    case Path::Column:
      return "column";
    case Path::Tilted:
      return "tilted";
    case Path::Steep:
      return "steep";
    case Path::Planar:
      return "planar";
    case Path::Rays:
      return "rays";
    case Path::TriColumn:
      return "tri-column";
    case Path::Trilinear:
      return "trilinear";
  }
  return "?";
}

Path parse_path(const std::string& s) {
  if (s == "auto") return Path::Auto;
  std::string names = "auto";
  for (Path p : kPaths) {
    if (s == path_name(p)) return p;
    names += std::string(", ") + path_name(p);
  }
  throw Error("path", "unknown path '" + s + "' (" + names + ")");
}

std::vector<Path> all_paths() { return {std::begin(kPaths), std::end(kPaths)}; }

std::string path_refusal(Path path, const ViewSetup& v, const Schedule& s, int block) {
  if (path == Path::Auto) return "";
  if (!s.bricked) return "the reference level has no paths";
  const bool cell = v.sampling == Sampling::Cell;
  const bool trilinear = path == Path::TriColumn || path == Path::Trilinear;
  if (cell && trilinear) return "it takes trilinear samples, the view cell samples";
  if (!cell && !trilinear) return "it takes cell samples, the view trilinear ones";
  const bool parallel_only = path != Path::Rays && path != Path::Trilinear;
  if (v.perspective && parallel_only) return "it needs a parallel camera";
  switch (path) {
    case Path::Column:
      if (v.q[1] != 2 || v.D[1] != 0 || v.Ec[1] != 0 || v.Er[0] != 0 || (v.has_slab && v.S.er != 0))
        return "it needs image columns along z at a fixed u (rotations about z at elevation 0)";
      break;
    case Path::Tilted:
      if (v.q[1] != 2 || v.Er[0] != 0) return "it needs a principal axis x or y, with rows at a fixed u";
      break;
    case Path::Steep:
      if (v.m != 2) return "it needs the principal axis z";
      if (s.simd && block < 7) return "its SIMD kernels need blocks of edge 7 or more";
      break;
    case Path::TriColumn:
      if (v.tri[0].er != 0 || v.tri[1].er != 0) return "it needs vertical sample planes (image columns at fixed x, y)";
      break;
    default:
      break;
  }
  return "";
}

Path choose_path(const ViewSetup& v, const Schedule& s, SimdTarget t, int block) {
  if (s.path != Path::Auto) {
    const std::string why = path_refusal(s.path, v, s, block);
    if (!why.empty()) throw Error("path", std::string(path_name(s.path)) + " cannot serve this view: " + why);
    return s.path;
  }
  auto serves = [&](Path p) { return path_refusal(p, v, s, block).empty(); };
  if (v.sampling == Sampling::Trilinear)
    return s.simd && serves(Path::TriColumn) && group_pays(t, v.tri[2].er) ? Path::TriColumn : Path::Trilinear;
  if (v.perspective) return Path::Rays;
  if (s.simd) {
    if (serves(Path::Column)) return Path::Column;
    if (serves(Path::Tilted) && group_pays(t, v.Er[1])) return Path::Tilted;
    // Views straight along z (no in-plane step from plane to plane) keep the straight-ray kernel's contiguous loads.
    const bool along_z = v.D[0] == 0 && v.D[1] == 0;
    if (serves(Path::Steep) && !along_z && steep_simd_supported(t)) return Path::Steep;
  }
  return Path::Planar;
}

}  // namespace mipcast
