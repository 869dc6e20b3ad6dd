#include <gtest/gtest.h>

#include <cmath>

#include "mipcast/error.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/reference.hpp"
#include "test_util.hpp"

using namespace mipcast;

namespace {

double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}

}  // namespace

TEST(Camera, BasisIsOrthonormalAndRightHanded) {
  for (double t : {0.0, 17.0, 90.0, 133.3, 180.0, 271.0, -45.0})
    for (double e : {-90.0, -30.0, 0.0, 12.5, 60.0, 90.0}) {
      const Camera c = make_camera(t, e);
      EXPECT_NEAR(dot(c.r, c.r), 1, 1e-12);
      EXPECT_NEAR(dot(c.u, c.u), 1, 1e-12);
      EXPECT_NEAR(dot(c.f, c.f), 1, 1e-12);
      EXPECT_NEAR(dot(c.r, c.f), 0, 1e-12);
      EXPECT_NEAR(dot(c.r, c.u), 0, 1e-12);
      const Vec3 rf = cross(c.r, c.f);
      for (int a = 0; a < 3; ++a) EXPECT_NEAR(rf[a], c.u[a], 1e-12);
    }
}

TEST(Camera, AxisAlignedAnglesAreExact) {
  Camera c = make_camera(0, 0);  // anterior view: left on the right, superior up, looking toward posterior
  EXPECT_EQ(c.r, (Vec3{1, 0, 0}));
  EXPECT_EQ(c.f, (Vec3{0, 1, 0}));
  EXPECT_EQ(c.u, (Vec3{0, 0, 1}));
  c = make_camera(90, 0);
  EXPECT_EQ(c.r, (Vec3{0, 1, 0}));
  EXPECT_EQ(c.f, (Vec3{-1, 0, 0}));
  c = make_camera(0, -90);  // axial view from the feet, anterior up
  EXPECT_EQ(c.f, (Vec3{0, 0, 1}));
  EXPECT_EQ(c.u, (Vec3{0, -1, 0}));
  c = make_camera(450, 0);
  EXPECT_EQ(c.r, (Vec3{0, 1, 0}));
  double s, co;
  sincos_deg(-90, s, co);
  EXPECT_EQ(s, -1);
  EXPECT_EQ(co, 0);
}

TEST(View, PrincipalAxisAndDefaults) {
  const std::array<int64_t, 3> dims{40, 30, 20};
  ViewParams p;
  ViewSetup v = make_view(dims, {1, 1, 1}, p);
  EXPECT_EQ(v.width, 40);
  EXPECT_EQ(v.height, 40);
  EXPECT_EQ(v.m, 1);
  const double diag = 2 * std::sqrt(19.5 * 19.5 + 14.5 * 14.5 + 9.5 * 9.5);
  EXPECT_DOUBLE_EQ(v.pixel, diag / 40);
  p.azimuth = 90;
  EXPECT_EQ(make_view(dims, {1, 1, 1}, p).m, 0);
  p.elevation = 90;
  EXPECT_EQ(make_view(dims, {1, 1, 1}, p).m, 2);
  p.elevation = 0;
  // Anisotropic spacing changes the principal axis: g = f / s.
  p.azimuth = 30;
  EXPECT_EQ(make_view(dims, {1, 1, 1}, p).m, 1);
  EXPECT_EQ(make_view(dims, {0.2, 1, 1}, p).m, 0);
}

TEST(View, RejectsBadValues) {
  const std::array<int64_t, 3> dims{8, 8, 8};
  ViewParams p;
  p.zoom = 0;
  EXPECT_THROW(make_view(dims, {1, 1, 1}, p), Error);
  p.zoom = 1;
  p.pixel_size = 1e12;
  EXPECT_THROW(make_view(dims, {1, 1, 1}, p), Error);
  p.pixel_size = 0;
  p.azimuth = NAN;
  EXPECT_THROW(make_view(dims, {1, 1, 1}, p), Error);
}

// Spacings a file's header can give (1e300 mm, whose extent is infinite; 1e-310 mm, whose ray direction is): the view
// is refused, or (perspective) its rays are empty; positions never reach the fixed-point arithmetic as NaN or beyond
// 64 bits (a fuzz finding: std::max dropped the NaN from the bound, and the sanitizers stopped at the ray's sum).
TEST(View, AbsurdSpacingIsRefusedOrRendersEmpty) {
  Volume v = make_phantom({6, 5, 4});
  for (const std::array<double, 3> sp :
       {std::array<double, 3>{1e300, 1e-300, 2.5}, {1e-310, 1, 1}, {1e300, 1e300, 1}, {1e-300, 1e-300, 1e-300}}) {
    v.spacing = sp;
    for (int kind = 0; kind < 3; ++kind) {
      ViewParams p;
      p.width = 12;
      p.height = 10;
      p.azimuth = 33;
      p.elevation = 21;
      if (kind == 1) p.sampling = Sampling::Trilinear;
      if (kind == 2) p.perspective = 40;
      SCOPED_TRACE(std::to_string(sp[0]) + "," + std::to_string(sp[1]) + " kind " + std::to_string(kind));
      try {
        const Image img = render_reference(v, make_view(v.dims, v.spacing, p));
        EXPECT_EQ(img.raw.size(), 120u);
      } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("is absurd for this volume"), std::string::npos) << e.what();
      }
    }
  }
}

namespace {

// The plain max along one index axis, laid out as the axis-aligned view shows it.
Image axis_max(const Volume& v, int axis, int W, int H, bool flip_cols, bool flip_rows, int col_axis, int row_axis) {
  Image img;
  img.width = W;
  img.height = H;
  img.raw.assign(size_t(W) * H, 0);
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c) {
      int64_t idx[3];
      idx[col_axis] = flip_cols ? W - 1 - c : c;
      idx[row_axis] = flip_rows ? H - 1 - r : r;
      uint16_t m = 0;
      for (int64_t k = 0; k < v.dims[axis]; ++k) {
        idx[axis] = k;
        m = std::max(m, v.at(idx[0], idx[1], idx[2]));
      }
      img.at(c, r) = m;
    }
  return img;
}

}  // namespace

TEST(Reference, AxisAlignedViewsEqualPlainMax) {
  // Isotropic spacing and pixel size = voxel size: pixel centres fall on voxel centres.
  const Volume v = test::hashed_volume({23, 17, 11}, {0.7, 0.7, 0.7}, ValueType::U16);
  ViewParams p;
  p.pixel_size = 0.7;
  struct Case {
    double t, e;
    int axis, col_axis, row_axis;
    bool flip_cols, flip_rows;
  };
  const Case cases[] = {
      {0, 0, 1, 0, 2, false, true},   // coronal: columns along +x, rows down along -z
      {90, 0, 0, 1, 2, false, true},  // sagittal from the patient's right... columns along +y
      {180, 0, 1, 0, 2, true, true},  // from posterior: mirrored
      {270, 0, 0, 1, 2, true, true},   {0, 90, 2, 0, 1, false, true},  // from above: rows down along -y
      {0, -90, 2, 0, 1, false, false},                                 // axial from the feet: anterior (-y) up
  };
  for (const Case& c : cases) {
    p.azimuth = c.t;
    p.elevation = c.e;
    p.width = int(v.dims[c.col_axis]);
    p.height = int(v.dims[c.row_axis]);
    const ViewSetup view = make_view(v.dims, v.spacing, p);
    ASSERT_EQ(view.m, c.axis) << c.t << " " << c.e;
    const Image ref = render_reference(v, view);
    const Image plain = axis_max(v, c.axis, p.width, p.height, c.flip_cols, c.flip_rows, c.col_axis, c.row_axis);
    EXPECT_EQ(ref.raw, plain.raw) << "azimuth " << c.t << " elevation " << c.e;
  }
}

TEST(Reference, OppositeViewsAreMirrorImages) {
  const Volume v = make_phantom({48, 40, 36}, {1.0, 0.8, 1.3});
  for (double t : {0.0, 90.0, 37.0, 131.0}) {
    ViewParams p;
    p.azimuth = t;
    p.elevation = t == 37.0 ? 21.0 : 0.0;
    p.width = 53;
    p.height = 47;
    const Image a = render_reference(v, make_view(v.dims, v.spacing, p));
    p.azimuth = t + 180;
    p.elevation = -p.elevation;  // the opposite direction f -> -f keeps u only with e -> -e
    const Image b = render_reference(v, make_view(v.dims, v.spacing, p));
    int differ = 0;
    for (int r = 0; r < a.height; ++r)
      for (int c = 0; c < a.width; ++c) {
        const int d =
            std::abs(int(a.raw[size_t(r) * a.width + c]) - int(b.raw[size_t(r) * b.width + (b.width - 1 - c)]));
        EXPECT_LE(d, 1) << t << " " << c << "," << r;
        differ += d != 0;
      }
    // Axis-aligned opposite views sample identical points; oblique ones may differ by rounding of 1 unit.
    if (std::fmod(t, 90.0) == 0)
      EXPECT_EQ(differ, 0) << t;
    else
      EXPECT_LT(differ, a.width * a.height / 50) << t;
  }
}
