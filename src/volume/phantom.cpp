// The built-in synthetic CT angiography phantom (values in Hounsfield units).

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <regex>

#include "mipcast/error.hpp"
#include "mipcast/volume.hpp"
#include "src/util/parallel.hpp"

namespace mipcast {

namespace {

uint64_t mix(uint64_t x) {  // splitmix64 finaliser: a deterministic per-voxel hash
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

struct Vec {
  double x, y, z;
};
Vec operator+(Vec a, Vec b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
Vec operator-(Vec a, Vec b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
Vec operator*(double s, Vec a) { return {s * a.x, s * a.y, s * a.z}; }
double dot(Vec a, Vec b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

struct Segment {
  Vec a, b;       // end points in normalised coordinates [-1, 1]^3
  double radius;  // in normalised units of the smallest half-extent
  int16_t hu;
};

class Rng {  // small deterministic generator for the vessel tree
 public:
  explicit Rng(uint64_t seed) : s_(seed) {}
  double uniform() { return double(mix(s_++) >> 11) * 0x1.0p-53; }
  double range(double lo, double hi) { return lo + (hi - lo) * uniform(); }

 private:
  uint64_t s_;
};

void grow(std::vector<Segment>& out, Rng& rng, Vec start, Vec dir, double length, double radius, int depth) {
  if (depth == 0 || radius < 0.004) return;
  Vec end = start + length * dir;
  end.x = std::clamp(end.x, -0.75, 0.75);
  end.y = std::clamp(end.y, -0.6, 0.6);
  end.z = std::clamp(end.z, -0.9, 0.9);
  out.push_back({start, end, radius, int16_t(480 + 200 * rng.uniform())});
  for (int child = 0; child < 2; ++child) {
    Vec d{dir.x + rng.range(-0.9, 0.9), dir.y + rng.range(-0.9, 0.9), dir.z + rng.range(-0.6, 0.6)};
    double n = std::sqrt(dot(d, d));
    d = (1.0 / n) * d;
    grow(out, rng, end, d, length * rng.range(0.55, 0.8), radius * rng.range(0.55, 0.75), depth - 1);
  }
}

}  // namespace

bool parse_phantom_spec(const std::string& spec, std::array<int64_t, 3>& dims) {
  if (spec.rfind("phantom:", 0) != 0) return false;
  static const std::regex one(R"(phantom:(\d{1,7}))");
  static const std::regex three(R"(phantom:(\d{1,7})x(\d{1,7})x(\d{1,7}))");
  std::smatch m;
  if (std::regex_match(spec, m, one)) {
    int64_t n = std::stoll(m[1]);
    dims = {n, n, n};
  } else if (std::regex_match(spec, m, three)) {
    dims = {std::stoll(m[1]), std::stoll(m[2]), std::stoll(m[3])};
  } else {
    throw Error(spec + ": bad phantom name (expected phantom:N or phantom:NXxNYxNZ)");
  }
  return true;
}

Volume make_phantom(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing, size_t memory_limit) {
  return make_phantom(dims, spacing, {0, dims[2] - 1}, memory_limit);
}

Volume make_phantom(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                    const std::array<int64_t, 2>& planes, size_t memory_limit) {
  const int64_t k0 = planes[0];  // v holds planes k0.. of the whole: plane k at k - k0
  Volume v;
  v.dims = {dims[0], dims[1], planes[1] - k0 + 1};
  v.spacing = spacing;
  v.type = ValueType::I16;
  v.allocate("phantom", memory_limit);

  // Vessel tree: an aorta-like trunk along z with recursive branches.
  std::vector<Segment> segs;
  Rng rng(20030526);
  segs.push_back({{0.3, -0.1, -0.9}, {0.3, -0.1, 0.6}, 0.07, 600});
  for (int b = 0; b < 6; ++b) {
    double z = -0.7 + 0.25 * b;
    double ang = rng.range(0, 6.283185307179586);
    Vec d{std::cos(ang), std::sin(ang) * 0.8, rng.range(-0.3, 0.5)};
    d = (1.0 / std::sqrt(dot(d, d))) * d;
    grow(segs, rng, {0.3, -0.1, z}, d, 0.35, 0.035, 6);
  }

  const double cx = (dims[0] - 1) / 2.0, cy = (dims[1] - 1) / 2.0, cz = (dims[2] - 1) / 2.0;
  // Half extents in mm, used to measure vessel distances in physical space.
  const Vec half{cx * spacing[0], cy * spacing[1], cz * spacing[2]};
  const double scale = std::min({half.x, half.y, half.z});
  auto to_mm = [&](Vec n) { return Vec{n.x * half.x, n.y * half.y, n.z * half.z}; };

  parallel_for_each(k0, planes[1] + 1, [&](int64_t k) {
    const double z = cz > 0 ? (k - cz) / cz : 0;
    // Ribs: the bone shell is present in bands along z.
    const bool rib = std::sin(z * 20.0) > 0.7;
    for (int64_t j = 0; j < dims[1]; ++j) {
      const double y = cy > 0 ? (j - cy) / cy : 0;
      for (int64_t i = 0; i < dims[0]; ++i) {
        const double x = cx > 0 ? (i - cx) / cx : 0;
        const uint64_t h = mix((uint64_t(k) * uint64_t(dims[1]) + uint64_t(j)) * uint64_t(dims[0]) + uint64_t(i));
        const int noise = int(h % 41) - 20;
        const double e = (x * x) / (0.85 * 0.85) + (y * y) / (0.7 * 0.7);
        int hu;
        if (e > 1.0 || std::abs(z) > 0.95) {
          hu = -1000 + noise / 2;
        } else {
          hu = 40 + noise;
          if (rib && e > 0.82 && e <= 0.93) hu = 650 + 3 * noise;
          const double sx = x, sy = (y - 0.5) / 0.7;
          if (sx * sx + sy * sy < 0.015) hu = 800 + 3 * noise;  // spine
        }
        v.raw[v.index(i, j, k - k0)] = v.to_raw(hu);
      }
    }
  });

  // Rasterise each vessel segment within its bounding box (capsules, max-combined).
  for (const Segment& s : segs) {
    const Vec a = to_mm(s.a), b = to_mm(s.b);
    const double r = s.radius * scale;
    const Vec ab = b - a;
    const double len2 = std::max(dot(ab, ab), 1e-12);
    int64_t lo[3], hi[3];
    const double mn[3] = {std::min(a.x, b.x) - r, std::min(a.y, b.y) - r, std::min(a.z, b.z) - r};
    const double mx[3] = {std::max(a.x, b.x) + r, std::max(a.y, b.y) + r, std::max(a.z, b.z) + r};
    const double c[3] = {cx, cy, cz};
    for (int d = 0; d < 3; ++d) {
      lo[d] = std::clamp<int64_t>(int64_t(std::floor(mn[d] / spacing[d] + c[d])), 0, dims[d] - 1);
      hi[d] = std::clamp<int64_t>(int64_t(std::ceil(mx[d] / spacing[d] + c[d])), 0, dims[d] - 1);
    }
    lo[2] = std::max(lo[2], k0);
    hi[2] = std::min(hi[2], planes[1]);
    if (lo[2] > hi[2]) continue;
    parallel_for_each(lo[2], hi[2] + 1, [&](int64_t k) {
      for (int64_t j = lo[1]; j <= hi[1]; ++j)
        for (int64_t i = lo[0]; i <= hi[0]; ++i) {
          const Vec p{(i - cx) * spacing[0], (j - cy) * spacing[1], (k - cz) * spacing[2]};
          const double t = std::clamp(dot(p - a, ab) / len2, 0.0, 1.0);
          const Vec d = p - (a + t * ab);
          const double dist2 = dot(d, d);
          if (dist2 <= r * r) {
            // Brighter at the centre (partial volume at the rim).
            const int hu = int(s.hu - 200.0 * dist2 / (r * r));
            uint16_t& dst = v.raw[v.index(i, j, k - k0)];
            dst = std::max(dst, v.to_raw(hu));
          }
        }
    });
  }
  v.update_range();
  return v;
}

}  // namespace mipcast
