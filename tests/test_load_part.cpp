// Loading part of a volume (LoadOptions::part): every reader gives the crop of its whole load.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>

#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "sample_files.hpp"
#include "test_util.hpp"

using namespace mipcast;
namespace fs = std::filesystem;

namespace {

using test::Image3;
using test::make_itk;
using test::pattern;

using Range = std::array<int64_t, 2>;

/// A chooser that returns `r`, after checking what the reader tells it (it may run in the reader's child).
PartChooser choose(Range r, std::array<int64_t, 3> whole_dims, int axis) {
  return [=](const std::array<int64_t, 3>& d, int a) -> Range {
    if (d != whole_dims || a != axis) throw Error("chooser: unexpected whole dims or axis");
    return r;
  };
}

/// Loads `inputs` whole, then several parts along `axis` (the canonical axis of the file's slices), and checks
/// each against the crop of the whole.
void expect_parts_are_crops(const std::vector<std::string>& inputs, LoadOptions opt, int axis) {
  SCOPED_TRACE(inputs.front());
  const Loaded whole = load_volume(inputs, opt);
  const Volume& w = whole.volume;
  EXPECT_EQ(whole.place.whole_dims, w.dims);
  EXPECT_EQ(whole.place.origin, (std::array<int64_t, 3>{0, 0, 0}));
  const int64_t n = w.dims[axis];
  ASSERT_GE(n, 5);
  for (const Range r : {Range{0, 1}, Range{0, n / 2}, Range{n / 2 - 1, n / 2}, Range{1, n - 2}, Range{n - 2, n - 1}}) {
    SCOPED_TRACE(std::to_string(r[0]) + ".." + std::to_string(r[1]));
    opt.part = choose(r, w.dims, axis);
    const Loaded part = load_volume(inputs, opt);
    const Volume& p = part.volume;
    std::array<int64_t, 3> dims = w.dims, origin{0, 0, 0};
    dims[axis] = r[1] - r[0] + 1;
    origin[axis] = r[0];
    ASSERT_EQ(p.dims, dims);
    EXPECT_EQ(part.place.whole_dims, w.dims);
    EXPECT_EQ(part.place.origin, origin);
    EXPECT_EQ(p.spacing, w.spacing);
    EXPECT_EQ(p.type, w.type);
    EXPECT_TRUE(p.map.exact);
    EXPECT_EQ(part.info.axis_to_canonical, whole.info.axis_to_canonical);
    EXPECT_EQ(part.info.flipped, whole.info.flipped);
    EXPECT_EQ(part.info.dims_as_read, whole.info.dims_as_read);
    for (int64_t k = 0; k < dims[2]; ++k)
      for (int64_t j = 0; j < dims[1]; ++j)
        for (int64_t i = 0; i < dims[0]; ++i)
          ASSERT_EQ(p.at(i, j, k), w.at(i + origin[0], j + origin[1], k + origin[2])) << i << "," << j << "," << k;
    uint16_t lo = 65535, hi = 0;
    for (const uint16_t v : p.raw) lo = std::min(lo, v), hi = std::max(hi, v);
    EXPECT_EQ(p.min_raw, lo);
    EXPECT_EQ(p.max_raw, hi);
  }
}

/// The part's error for the chooser `c`, or "" if it loaded.
std::string part_error(const std::vector<std::string>& inputs, LoadOptions opt, const PartChooser& c) {
  opt.part = c;
  try {
    load_volume(inputs, opt);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

/// A 6x5x7 int16 image, its file axis 2 along canonical axis `axis`, flipped or not.
Image3::Pointer oriented_image(int axis, bool flipped) {
  auto img = make_itk(6, 5, 7, {0.5, 0.75, 2.0});
  Image3::DirectionType d;
  d.Fill(0);
  const int rest[3][2] = {{1, 2}, {0, 2}, {0, 1}};  // the canonical axes of file axes 0 and 1
  d[rest[axis][0]][0] = 1;
  d[rest[axis][1]][1] = -1;
  d[axis][2] = flipped ? -1 : 1;
  img->SetDirection(d);
  return img;
}

}  // namespace

TEST(LoadPart, PhantomPlanesAreTheWholesPlanes) {
  expect_parts_are_crops({"phantom:23x17x11"}, {}, 2);
  LoadOptions o;
  o.spacing = std::array<double, 3>{0.7, 0.9, 1.3};
  expect_parts_are_crops({"phantom:20x16x9"}, o, 2);
}

TEST(LoadPart, RawSingleFileAndSlices) {
  const auto dir = test::temp_dir("part_raw");
  fs::create_directories(dir / "slices");
  std::string all;
  std::vector<std::string> slice_files;
  for (int z = 0; z < 7; ++z) {
    std::string slice;
    for (int y = 0; y < 3; ++y)
      for (int x = 0; x < 4; ++x) {
        const int16_t v = pattern(x, y, z);
        slice.append(reinterpret_cast<const char*>(&v), 2);
      }
    all += slice;
    slice_files.push_back((dir / "slices" / ("s." + std::to_string(z + 1))).string());
    std::ofstream(slice_files.back(), std::ios::binary) << slice;
  }
  std::ofstream(dir / "v.raw", std::ios::binary) << all;
  LoadOptions o;
  o.raw_dims = std::array<int64_t, 3>{4, 3, 7};
  o.raw_type = "i16le";
  o.spacing = std::array<double, 3>{1, 1, 2};
  expect_parts_are_crops({(dir / "v.raw").string()}, o, 2);
  expect_parts_are_crops({(dir / "slices").string()}, o, 2);
  expect_parts_are_crops(slice_files, o, 2);
}

TEST(LoadPart, DicomSeries) {
  const auto dir = test::temp_dir("part_dicom");
  test::write_dicom_series(dir, 7, 2.5, "1.2.826.0.1.3680043.9.9999.21");
  expect_parts_are_crops({dir.string()}, {}, 2);
  // Positions decreasing with the instance order.
  const auto down = test::temp_dir("part_dicom_down");
  test::write_dicom_series(down, 6, -1.5, "1.2.826.0.1.3680043.9.9999.22");
  expect_parts_are_crops({down.string()}, {}, 2);
}

TEST(LoadPart, NiftiNrrdAndMetaImage) {
  const auto dir = test::temp_dir("part_itk");
  auto img = make_itk(6, 5, 7, {0.5, 0.75, 2.0});
  const std::string files[] = {"a.mha", "b.mha", "c.mhd", "d.nrrd", "e.nhdr", "f.nii", "g.nii.gz"};
  for (int i = 0; i < 7; ++i) {
    const std::string path = (dir / files[i]).string();
    test::write_itk(img, path, i % 2 == 1);
    expect_parts_are_crops({path}, {}, 2);
  }
}

TEST(LoadPart, FlippedAndPermutedSliceAxes) {
  const auto dir = test::temp_dir("part_orient");
  for (const std::string ext : {".mha", ".nrrd", ".nii"})
    for (int axis = 0; axis < 3; ++axis)
      for (const bool flipped : {false, true}) {
        const std::string path = (dir / ("o" + std::to_string(axis) + (flipped ? "f" : "") + ext)).string();
        test::write_itk(oriented_image(axis, flipped), path, false);
        const Loaded l = load_volume({path}, {});
        ASSERT_EQ(l.info.axis_to_canonical[2], axis) << path;
        ASSERT_EQ(l.info.flipped[2], flipped) << path;
        expect_parts_are_crops({path}, {}, axis);
      }
}

TEST(LoadPart, BadRangesNameThePart) {
  const auto dir = test::temp_dir("part_bad");
  const std::string nrrd = (dir / "v.nrrd").string();
  test::write_itk(make_itk(6, 5, 7, {1, 1, 1}), nrrd, false);
  for (const std::string& in : {std::string("phantom:8x8x6"), nrrd}) {
    const int64_t n = in == nrrd ? 7 : 6;
    for (const Range r : {Range{3, 2}, Range{-1, 2}, Range{0, n}, Range{4, 4}, Range{n - 1, n + 1}}) {
      const std::string m = part_error({in}, {}, [&](auto&&, int) { return r; });
      EXPECT_EQ(m.rfind("part: planes " + std::to_string(r[0]) + ".." + std::to_string(r[1]), 0), 0u)
          << in << ": " << m;
    }
    EXPECT_EQ(part_error({in}, {}, [&](auto&&, int) { return Range{n - 2, n - 1}; }), "");
  }
  // The parameter is named in-process.
  LoadOptions o;
  o.part = [](auto&&, int) { return Range{5, 1}; };
  try {
    load_volume({"phantom:8x8x6"}, o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.parameter(), "part");
  }
  // A chooser's own error reaches the caller, from the reader's child too.
  EXPECT_EQ(part_error({nrrd}, {}, [](auto&&, int) -> Range { throw Error("ranks: too many"); }), "ranks: too many");
}

TEST(LoadPart, RangeMappedDataIsRefused) {
  const auto dir = test::temp_dir("part_float");
  const std::string path = (dir / "f.mha").string();
  test::write_itk(
      test::make_float_itk(4, 4, 6, [](int x, int y, int z) { return 0.25f * float(x + 4 * y + 16 * z) - 3.0f; }), path,
      false);
  const PartChooser first_two = [](auto&&, int) { return Range{0, 1}; };
  EXPECT_EQ(part_error({path}, {}, first_two),
            path + ": loading a part needs integer data that fits 16 bits (this file stores float); convert it first");
  // Raw data wider than 16 bits.
  std::string raw;
  for (int i = 0; i < 4 * 4 * 6; ++i) {
    const int32_t v = i * 1000;
    raw.append(reinterpret_cast<const char*>(&v), 4);
  }
  std::ofstream(dir / "w.raw", std::ios::binary) << raw;
  LoadOptions o;
  o.raw_dims = std::array<int64_t, 3>{4, 4, 6};
  o.raw_type = "i32le";
  o.spacing = std::array<double, 3>{1, 1, 1};
  const std::string m = part_error({(dir / "w.raw").string()}, o, [](auto&&, int) { return Range{4, 5}; });
  EXPECT_NE(m.find("w.raw: loading a part needs integer data that fits 16 bits (this file stores i32le)"),
            std::string::npos)
      << m;
  // Floats that hold integers convert exactly: a part is the whole's crop.
  test::write_itk(test::make_float_itk(4, 4, 6, [](int x, int y, int z) { return float(pattern(x, y, z)); }), path,
                  false);
  expect_parts_are_crops({path}, {}, 2);
}

// The streaming readers need memory for the part only, where the whole would exceed the limit.
TEST(LoadPart, MemoryLimitAppliesToThePart) {
  const auto dir = test::temp_dir("part_memory");
  auto img = make_itk(6, 5, 40, {1, 1, 1});
  const std::string nii = (dir / "v.nii").string(), mha = (dir / "v.mha").string();
  test::write_itk(img, nii, false);
  test::write_itk(img, mha, false);
  fs::create_directories(dir / "dicom");
  test::write_dicom_series(dir / "dicom", 40, 1.0, "1.2.826.0.1.3680043.9.9999.23");
  LoadOptions o;
  o.memory_limit = 1000;  // the whole needs 2400 bytes at 16 bits, the part 240
  for (const std::string& in : {std::string("phantom:6x5x40"), nii, mha, (dir / "dicom").string()}) {
    SCOPED_TRACE(in);
    EXPECT_THROW(load_volume({in}, o), Error);
    EXPECT_EQ(part_error({in}, o, [](auto&&, int) { return Range{10, 13}; }), "");
  }
  // An uncompressed NRRD's voxels are read by mipcast, the part's slices only; a compressed one is read whole by ITK
  // (which cannot stream it): the whole's memory is checked.
  const std::string nrrd = (dir / "v.nrrd").string(), gz = (dir / "z.nrrd").string();
  test::write_itk(img, nrrd, false);
  test::write_itk(img, gz, true);
  EXPECT_EQ(part_error({nrrd}, o, [](auto&&, int) { return Range{10, 13}; }), "");
  EXPECT_NE(part_error({gz}, o, [](auto&&, int) { return Range{10, 13}; }).find("memory limit"), std::string::npos);
}

// LoadOptions::progress: every reader reports the fraction of slices read, rising to 1, in the process itself and
// from the reader child (compressed MetaImage and NRRD), whole and in parts.
TEST(LoadProgress, EveryReaderReportsUpToOne) {
  const auto dir = test::temp_dir("load_progress");
  auto img = make_itk(6, 5, 7, {0.5, 0.75, 2.0});
  std::vector<std::pair<std::vector<std::string>, LoadOptions>> inputs;
  for (int i = 0; i < 6; ++i) {
    const std::string files[] = {"a.mha", "b.mha", "d.nrrd", "e.nhdr", "f.nii", "g.nii.gz"};
    const std::string path = (dir / files[i]).string();
    test::write_itk(img, path, i == 1 || i == 3 || i == 5);
    inputs.push_back({{path}, {}});
  }
  fs::create_directories(dir / "dicom");
  test::write_dicom_series(dir / "dicom", 7, 2.5, "1.2.826.0.1.3680043.9.9999.31");
  inputs.push_back({{(dir / "dicom").string()}, {}});
  {
    std::string all;
    for (int z = 0; z < 7; ++z)
      for (int y = 0; y < 3; ++y)
        for (int x = 0; x < 4; ++x) {
          const int16_t v = pattern(x, y, z);
          all.append(reinterpret_cast<const char*>(&v), 2);
        }
    std::ofstream(dir / "v.raw", std::ios::binary) << all;
    LoadOptions o;
    o.raw_dims = std::array<int64_t, 3>{4, 3, 7};
    o.raw_type = "i16le";
    o.spacing = std::array<double, 3>{1, 1, 2};
    inputs.push_back({{(dir / "v.raw").string()}, o});
  }
  for (auto [files, opt] : inputs) {
    for (const bool part : {false, true}) {
      SCOPED_TRACE(files.front() + (part ? " part" : ""));
      if (part) opt.part = [](const std::array<int64_t, 3>&, int) { return Range{2, 4}; };
      std::vector<double> seen;
      opt.progress = [&](double f) { seen.push_back(f); };
      load_volume(files, opt);
      ASSERT_FALSE(seen.empty());
      EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end()));
      EXPECT_GT(seen.front(), 0);
      EXPECT_EQ(seen.back(), 1);
    }
  }
  fs::remove_all(dir);
}
