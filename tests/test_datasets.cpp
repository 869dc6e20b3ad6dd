// The real scans in ../shared/datasets (skipped when absent): dims, spacing, orientation and values as listed
// in its MANIFEST.md.
#include <gtest/gtest.h>

#include "mipcast/io.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/window.hpp"
#include "test_util.hpp"

using namespace mipcast;

namespace {

struct Expect {
  const char* name;
  std::vector<std::string> inputs;  // relative to the datasets folder
  LoadOptions opt;
  std::array<int64_t, 3> dims;
  std::array<double, 3> spacing;
  double lo, hi;  // physical value range
  bool exact;
  double obliquity_min, obliquity_max;
};

void PrintTo(const Expect& e, std::ostream* os) { *os << e.name; }

std::vector<Expect> expectations() {
  LoadOptions raw;
  raw.raw_dims = std::array<int64_t, 3>{256, 256, 113};
  raw.raw_type = "u16be";
  raw.spacing = std::array<double, 3>{1, 1, 2};
  return {
      {"lidc",
       {"lidc-idri-0001-ct-contrast/dicom"},
       {},
       {512, 512, 133},
       {0.703125, 0.703125, 2.5},
       -2048,
       3071,
       true,
       0,
       0.01},
      {"vs-seg", {"vs-seg-mr-t1/dicom"}, {}, {512, 512, 120}, {0.41, 0.41, 1.5}, 0, 1826, true, 0, 0.01},
      {"cthead", {"stanford-cthead/slices"}, raw, {256, 256, 113}, {1, 1, 2}, 0, 3272, true, 0, 0},
      {"chris-mra",
       {"chris-mra-tof-8bit/chris_MRA.nii.gz"},
       {},
       {304, 364, 127},
       {0.521, 0.521, 0.65},
       0,
       254,
       true,
       1,
       10},
      {"topcow-mra",
       {"topcow-cow-crops/example_input_dummy_mra.mha"},
       {},
       {140, 123, 34},
       {0.297, 0.297, 0.6},
       13,
       1149,
       false,
       0.5,
       10},
      {"topcow-cta",
       {"topcow-cow-crops/example_input_dummy_cta.mha"},
       {},
       {94, 81, 32},
       {0.439, 0.439, 0.7},
       -1024,
       1073,
       false,
       0,
       0.01},
  };
}

}  // namespace

class Dataset : public ::testing::TestWithParam<Expect> {};

TEST_P(Dataset, MatchesManifest) {
  const std::string root = test::datasets_dir();
  if (root.empty()) GTEST_SKIP() << "no ../shared/datasets";
  const Expect& e = GetParam();
  std::vector<std::string> inputs;
  for (const auto& i : e.inputs) inputs.push_back(root + "/" + i);
  const Loaded l = load_volume(inputs, e.opt);
  const Volume& v = l.volume;
  EXPECT_EQ(v.dims, e.dims);
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(v.spacing[a], e.spacing[a], 0.002) << a;
  EXPECT_EQ(v.map.exact, e.exact);
  const double tol = e.exact ? 0.0 : 0.6;  // float inputs: rounded to 1 part in 65535, values rounded in the manifest
  EXPECT_NEAR(v.map.physical(v.value(v.min_raw)), e.lo, tol);
  EXPECT_NEAR(v.map.physical(v.value(v.max_raw)), e.hi, tol);
  EXPECT_GE(l.info.obliquity_deg, e.obliquity_min);
  EXPECT_LE(l.info.obliquity_deg, e.obliquity_max);
}

INSTANTIATE_TEST_SUITE_P(Shared, Dataset, ::testing::ValuesIn(expectations()), [](const auto& info) {
  std::string n = info.param.name;
  for (char& c : n)
    if (c == '-') c = '_';
  return n;
});

TEST(DatasetOrientation, NiftiRasIsFlippedToLps) {
  const std::string root = test::datasets_dir();
  if (root.empty()) GTEST_SKIP() << "no ../shared/datasets";
  const Loaded l = load_volume({root + "/chris-mra-tof-8bit/chris_MRA.nii.gz"}, {});
  // The file's first two axes run toward Right and Anterior (RAS storage): both are flipped into LPS.
  EXPECT_EQ(l.info.axis_to_canonical, (std::array<int, 3>{0, 1, 2}));
  EXPECT_EQ(l.info.flipped, (std::array<bool, 3>{true, true, false}));
}

// A coronal MIP of the contrast chest CT: padding (-2048 HU) outside the scanner's field of view and no-sample
// pixels are the image's minimum, and a contrast bolus reaches the ceiling (3071 HU). The default window
// leaves the padding out and clips the bolus, so it spans air to bone rather than -2048..3071.
TEST(DatasetWindow, ContrastChestCtMipShowsAnatomy) {
  const std::string root = test::datasets_dir();
  if (root.empty()) GTEST_SKIP() << "no ../shared/datasets";
  const Loaded l = load_volume({root + "/lidc-idri-0001-ct-contrast/dicom"}, {});
  const Volume& v = l.volume;
  ViewParams p;
  p.width = p.height = 128;
  const Image img = render_reference(v, make_view(v.dims, v.spacing, p));
  const Window w = default_window(img, Mode::Mip, RawRange{v.min_raw, v.max_raw});
  EXPECT_GE(w.lo(), -1024) << w.lo() << " .. " << w.hi();
  EXPECT_LE(w.lo(), -500) << w.lo() << " .. " << w.hi();  // air outside the body is black
  EXPECT_GE(w.hi(), 1000) << w.lo() << " .. " << w.hi();  // bone is near white
  EXPECT_LE(w.hi(), 2000) << w.lo() << " .. " << w.hi();
}
