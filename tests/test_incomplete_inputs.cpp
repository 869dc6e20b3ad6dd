// Files whose header declares more (or other) than they hold: every reader, every voxel type, plain and
// compressed; and geometry that is no geometry. Each is an error naming the file, never a volume of zeros.
#include <gtest/gtest.h>
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include "cli_util.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "sample_files.hpp"
#include "test_util.hpp"

using namespace mipcast;
namespace fs = std::filesystem;

namespace {

struct VoxelType {
  const char* name;  // as in the test names
  int nifti, bytes;  // NIfTI datatype code, bytes per voxel
  const char *nrrd, *meta;
};
const VoxelType kTypes[] = {{"u8", 2, 1, "uchar", "MET_UCHAR"},      {"i8", 256, 1, "signed char", "MET_CHAR"},
                            {"u16", 512, 2, "ushort", "MET_USHORT"}, {"i16", 4, 2, "short", "MET_SHORT"},
                            {"u32", 768, 4, "uint", "MET_UINT"},     {"i32", 8, 4, "int", "MET_INT"},
                            {"f32", 16, 4, "float", "MET_FLOAT"},    {"f64", 64, 8, "double", "MET_DOUBLE"}};
constexpr int kNx = 12, kNy = 10, kNz = 16;

/// kNx x kNy x kNz voxels of type t, values 1..100 (so that a zero fill would show).
std::string voxels(const VoxelType& t) {
  std::string out;
  for (int i = 0; i < kNx * kNy * kNz; ++i) {
    const int v = 1 + (i * 7) % 100;
    char b[8];
    if (t.name[0] == 'f' && t.bytes == 4) {
      const float f = float(v);
      std::memcpy(b, &f, 4);
    } else if (t.name[0] == 'f') {
      const double d = v;
      std::memcpy(b, &d, 8);
    } else {
      const int64_t n = v;
      std::memcpy(b, &n, 8);  // little-endian: the low bytes first
    }
    out.append(b, size_t(t.bytes));
  }
  return out;
}

std::string nifti_header(const VoxelType& t, float slope, float inter, std::array<float, 3> pixdim = {1, 1, 1}) {
  char h[352] = {};
  const auto put32 = [&](int at, int32_t v) { std::memcpy(h + at, &v, 4); };
  const auto put16 = [&](int at, int16_t v) { std::memcpy(h + at, &v, 2); };
  const auto putf = [&](int at, float v) { std::memcpy(h + at, &v, 4); };
  put32(0, 348);
  const int16_t dim[8] = {3, kNx, kNy, kNz, 1, 1, 1, 1};
  for (int i = 0; i < 8; ++i) put16(40 + 2 * i, dim[i]);
  put16(70, int16_t(t.nifti));
  put16(72, int16_t(t.bytes * 8));
  putf(76, 1);
  for (int i = 0; i < 3; ++i) putf(80 + 4 * i, pixdim[size_t(i)]);
  putf(108, 352);
  putf(112, slope);
  putf(116, inter);
  std::memcpy(h + 344, "n+1", 4);
  return std::string(h, 352);
}

std::string nrrd_header(const VoxelType& t, const std::string& encoding, const std::string& geometry) {
  return "NRRD0004\ntype: " + std::string(t.nrrd) + "\ndimension: 3\nsizes: " + std::to_string(kNx) + " " +
         std::to_string(kNy) + " " + std::to_string(kNz) + "\n" + geometry + "\nendian: little\nencoding: " + encoding +
         "\n\n";
}

std::string meta_header(const VoxelType& t, bool compressed, size_t compressed_size, const std::string& spacing) {
  std::string h = "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\nCompressedData = ";
  h += compressed ? "True\nCompressedDataSize = " + std::to_string(compressed_size) + "\n" : "False\n";
  return h + "ElementSpacing = " + spacing + "\nDimSize = " + std::to_string(kNx) + " " + std::to_string(kNy) + " " +
         std::to_string(kNz) + "\nElementType = " + t.meta + "\nElementDataFile = LOCAL\n";
}

std::string gzip(const std::string& s) {
  std::string out(compressBound(uLong(s.size())) + 64, '\0');
  z_stream z{};
  deflateInit2(&z, 6, Z_DEFLATED, 16 + 15, 8, Z_DEFAULT_STRATEGY);
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(s.data()));
  z.avail_in = uInt(s.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = uInt(out.size());
  deflate(&z, Z_FINISH);
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

std::string zlib(const std::string& s) {
  uLongf n = compressBound(uLong(s.size()));
  std::string out(n, '\0');
  compress2(reinterpret_cast<Bytef*>(out.data()), &n, reinterpret_cast<const Bytef*>(s.data()), uLong(s.size()), 6);
  out.resize(n);
  return out;
}

void write(const fs::path& p, const std::string& bytes) { std::ofstream(p, std::ios::binary) << bytes; }

/// Loading `p` is an Error naming it and saying `needle`.
void expect_refused(const fs::path& p, const std::string& needle, const LoadOptions& o = {}) {
  try {
    load_volume({p.string()}, o);
    ADD_FAILURE() << p << " loaded";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.rfind(p.string() + ": ", 0), 0u) << m;
    EXPECT_NE(m.find(needle), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
}

/// Loading the directory `input` is an Error naming `file` and saying `needle`.
void expect_refused_in(const fs::path& input, const fs::path& file, const std::string& needle) {
  try {
    load_volume({input.string()}, {});
    ADD_FAILURE() << input << " loaded";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.rfind(file.string() + ": ", 0), 0u) << m;
    EXPECT_NE(m.find(needle), std::string::npos) << m;
  }
}

class IncompleteInputs : public ::testing::Test {
 protected:
  void SetUp() override { dir = test::temp_dir("incomplete"); }
  void TearDown() override { fs::remove_all(dir); }
  fs::path dir;
};

// Every voxel type, NIfTI (plain and gzip, scaled and not), NRRD (raw, gzip), MetaImage (raw, zlib): the whole file
// loads with its values; cut within its voxels, or with the compressed stream holding half of them or more than
// declared, it is refused.
TEST_F(IncompleteInputs, EveryFormatAndTypeHoldsAllItsVoxelsOrIsRefused) {
  for (const VoxelType& t : kTypes) {
    SCOPED_TRACE(t.name);
    const std::string v = voxels(t), half = v.substr(0, v.size() / 2);
    const std::string name = t.name;
    struct Case {
      std::string file, whole, cut_bytes, half_voxels, too_long;
    };
    std::vector<Case> cases;
    for (const float slope : {0.0f, 0.5f}) {
      const std::string h = nifti_header(t, slope, slope ? 3.0f : 0.0f), s = slope ? "s" : "";
      cases.push_back({name + s + ".nii", h + v, (h + v).substr(0, (h + v).size() / 2), "", ""});
      const std::string gz = gzip(h + v);
      cases.push_back({name + s + ".nii.gz", gz, gz.substr(0, gz.size() / 2), gzip(h + half), gzip(h + v + "xxxx")});
    }
    const std::string nr = nrrd_header(t, "raw", "spacings: 1 1 1"), ng = nrrd_header(t, "gzip", "spacings: 1 1 1");
    cases.push_back({name + ".nrrd", nr + v, nr + half, "", ""});
    const std::string gz = gzip(v);
    cases.push_back({name + "gz.nrrd", ng + gz, ng + gz.substr(0, gz.size() / 2), ng + gzip(half), ng + gzip(v + "x")});
    cases.push_back(
        {name + ".mha", meta_header(t, false, 0, "1 1 1") + v, meta_header(t, false, 0, "1 1 1") + half, "", ""});
    const std::string z = zlib(v), zh = zlib(half), zl = zlib(v + "x");
    cases.push_back({name + "z.mha", meta_header(t, true, z.size(), "1 1 1") + z,
                     meta_header(t, true, z.size(), "1 1 1") + z.substr(0, z.size() / 2),
                     meta_header(t, true, zh.size(), "1 1 1") + zh, meta_header(t, true, zl.size(), "1 1 1") + zl});
    for (const Case& c : cases) {
      SCOPED_TRACE(c.file);
      const fs::path p = dir / c.file;
      write(p, c.whole);
      const Loaded l = load_volume({p.string()}, {});
      EXPECT_EQ(l.volume.dims, (std::array<int64_t, 3>{kNx, kNy, kNz}));
      EXPECT_GT(l.volume.map.physical(l.volume.value(l.volume.at(kNx - 1, kNy - 1, kNz - 1))), 0.5);
      write(p, c.cut_bytes);
      expect_refused(p, "cut short");
      if (!c.half_voxels.empty()) {
        write(p, c.half_voxels);
        expect_refused(p, "cut short");
      }
      if (!c.too_long.empty()) {
        write(p, c.too_long);
        expect_refused(p, "more than");
      }
    }
  }
}

// A gzip stream whose CRC does not match, in each compressed format.
TEST_F(IncompleteInputs, CorruptStreamsAreRefused) {
  const VoxelType& t = kTypes[3];
  const std::string v = voxels(t);
  std::string gz = gzip(nifti_header(t, 0.5f, 1.0f) + v);
  gz[gz.size() - 6] = char(gz[gz.size() - 6] ^ 1);
  write(dir / "crc.nii.gz", gz);
  expect_refused(dir / "crc.nii.gz", "corrupt gzip data");
  std::string g = gzip(v);
  g[g.size() - 6] = char(g[g.size() - 6] ^ 1);
  write(dir / "crc.nrrd", nrrd_header(t, "gzip", "spacings: 1 1 1") + g);
  expect_refused(dir / "crc.nrrd", "corrupt gzip data");
  std::string z = zlib(v);
  z[z.size() - 2] = char(z[z.size() - 2] ^ 1);  // the Adler-32 checksum
  write(dir / "crc.mha", meta_header(t, true, z.size(), "1 1 1") + z);
  expect_refused(dir / "crc.mha", "corrupt zlib data");
  write(dir / "bz.nrrd", nrrd_header(t, "bzip2", "spacings: 1 1 1") + "BZh9");
  expect_refused(dir / "bz.nrrd", "bzip2 encoding is not supported");
}

// Spacing that is no spacing, and directions that span no volume: refused, naming the field and saying that a given
// spacing overrides it; with the spacing given, the file loads as its valid twin does.
TEST_F(IncompleteInputs, GeometryThatIsNoGeometryIsRefusedUnlessTheSpacingIsGiven) {
  const VoxelType& t = kTypes[3];
  const std::string v = voxels(t);
  write(dir / "good.nrrd", nrrd_header(t, "raw", "spacings: 1 1 1") + v);
  const Loaded good = load_volume({(dir / "good.nrrd").string()}, {});
  LoadOptions given;
  given.spacing = std::array<double, 3>{1, 1, 1};
  struct Case {
    std::string file, bytes, field;
  };
  std::vector<Case> cases;
  for (const char* bad : {"0", "-1", "nan", "inf"}) {
    const float f = float(std::strtod(bad, nullptr));
    const std::string b = bad;
    cases.push_back({"p" + b + ".nii", nifti_header(t, 0, 0, {1, f, 1}) + v, "pixdim[2]"});
    cases.push_back({"p" + b + ".nii.gz", gzip(nifti_header(t, 0, 0, {f, 1, 1}) + v), "pixdim[1]"});
    cases.push_back({"s" + b + ".nrrd", nrrd_header(t, "raw", "spacings: 1 1 " + b) + v, "spacings (axis 2)"});
    cases.push_back({"g" + b + ".nrrd", nrrd_header(t, "gzip", "spacings: " + b + " 1 1") + gzip(v), "spacings"});
    cases.push_back({"e" + b + ".mha", meta_header(t, false, 0, b + " 1 1") + v, "ElementSpacing (axis 0)"});
    const std::string z = zlib(v);
    cases.push_back({"z" + b + ".mha", meta_header(t, true, z.size(), "1 " + b + " 1") + z, "ElementSpacing"});
  }
  const std::string space = "space: left-posterior-superior\nspace origin: (0,0,0)\nspace directions: ";
  cases.push_back({"zero.nrrd", nrrd_header(t, "raw", space + "(1,0,0) (0,0,0) (0,0,1)") + v, "space directions"});
  cases.push_back({"nan.nrrd", nrrd_header(t, "raw", space + "(1,0,0) (0,1,0) (0,0,nan)") + v, "space directions"});
  cases.push_back({"parallel.nrrd", nrrd_header(t, "raw", space + "(1,0,0) (0,1,0) (0,2,0)") + v, "parallel"});
  for (const Case& c : cases) {
    SCOPED_TRACE(c.file);
    const fs::path p = dir / c.file;
    write(p, c.bytes);
    expect_refused(p, c.field);
    expect_refused(p, kSpacingOverride);
    const Loaded l = load_volume({p.string()}, given);
    EXPECT_EQ(l.volume.dims, good.volume.dims);
    EXPECT_EQ(l.volume.spacing, good.volume.spacing);
    EXPECT_EQ(l.volume.raw, good.volume.raw);
  }
  // Sheared but valid: loads, with the obliquity said.
  write(dir / "sheared.nrrd", nrrd_header(t, "raw", space + "(1,0,0) (0.2,1,0) (0,0,1)") + v);
  const Loaded sheared = load_volume({(dir / "sheared.nrrd").string()}, {});
  EXPECT_FALSE(sheared.info.warnings.empty());
}

/// Sets the value of element (group, element) of a DICOM file written in implicit VR little endian, as the test
/// series are (tag, a 4-byte length, the value), padded with spaces to the element's length.
void set_element(const fs::path& file, uint16_t group, uint16_t element, std::string value) {
  std::string b = test::slurp(file);
  const char tag[4] = {char(group & 0xff), char(group >> 8), char(element & 0xff), char(element >> 8)};
  const size_t at = b.find(std::string(tag, 4));
  ASSERT_NE(at, std::string::npos);
  size_t len = 0;
  for (int i = 3; i >= 0; --i) len = len << 8 | uint8_t(b[at + 4 + size_t(i)]);
  ASSERT_LE(value.size(), len);
  value.resize(len, ' ');
  b.replace(at + 8, len, value);
  write(file, b);
}

/// A 3-slice series in `series` with element (group, element) set to `value` in every file.
void write_series_with(const fs::path& series, uint16_t group, uint16_t element, const std::string& value) {
  fs::create_directories(series);
  test::write_dicom_series(series, 3, 2.0, "1.2.3.4");
  for (const auto& e : fs::directory_iterator(series)) set_element(e.path(), group, element, value);
}

/// Loading `series` is an Error naming one of its files and `field`, and saying that a given spacing overrides it.
void expect_geometry_refused(const fs::path& series, const std::string& field) {
  try {
    load_volume({series.string()}, {});
    ADD_FAILURE() << "loaded";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.rfind(series.string() + "/", 0), 0u) << m;
    EXPECT_NE(m.find(field), std::string::npos) << m;
    EXPECT_NE(m.find(kSpacingOverride), std::string::npos) << m;
  }
}

// A DICOM series whose Pixel Spacing is zero or no number (GDCM takes the first for 1 mm and leaves the second
// undefined): refused, naming a file and the element, unless the spacing is given.
TEST_F(IncompleteInputs, DicomPixelSpacingThatIsNoSpacingIsRefused) {
  for (const std::string bad : {"0.0", "nan", "-.5"}) {
    SCOPED_TRACE(bad);
    const fs::path series = dir / ("series" + bad);
    write_series_with(series, 0x0028, 0x0030, bad + "\\.5");
    expect_geometry_refused(series, "Pixel Spacing (0028,0030)");
    LoadOptions given;
    given.spacing = std::array<double, 3>{0.5, 0.5, 2};
    EXPECT_EQ(load_volume({series.string()}, given).volume.spacing, (std::array<double, 3>{0.5, 0.5, 2}));
  }
}

// A DICOM series whose Image Orientation (Patient) is parallel or not finite (GDCM takes it for the identity):
// refused, naming a file and the element, unless the spacing is given.
TEST_F(IncompleteInputs, DicomOrientationThatSpansNoPlaneIsRefused) {
  int n = 0;
  for (const std::string bad : {"1\\0\\0\\1\\0\\0", "1\\0\\0\\0\\1\\x", "0\\0\\0\\0\\1\\0"}) {
    SCOPED_TRACE(bad);
    const fs::path series = dir / ("orientation" + std::to_string(n++));
    write_series_with(series, 0x0020, 0x0037, bad);
    expect_geometry_refused(series, "Image Orientation (Patient) (0020,0037)");
    LoadOptions given;
    given.spacing = std::array<double, 3>{0.5, 0.5, 2};
    EXPECT_EQ(load_volume({series.string()}, given).volume.dims, (std::array<int64_t, 3>{5, 4, 3}));
  }
}

// A DICOM slice whose Image Position (Patient) is no number (GDCM read it as 0, moving the slice): refused, naming it.
TEST_F(IncompleteInputs, DicomPositionThatIsNoNumberIsRefused) {
  const fs::path series = dir / "position";
  fs::create_directories(series);
  test::write_dicom_series(series, 3, 2.0, "1.2.3.7");
  const fs::path victim = *fs::directory_iterator(series);
  set_element(victim, 0x0020, 0x0032, "nan\\0\\0");
  expect_refused_in(series, victim, "Image Position (Patient) (0020,0032) is 'nan");
}

// A deflated DICOM data set cut short: GDCM read what it held and the series scan left the file out without a word,
// so the series rendered with a slice missing. Now an error naming the file.
TEST_F(IncompleteInputs, DeflatedDicomCutShortIsRefused) {
  if (std::string(MIPCAST_GDCMCONV).empty()) GTEST_SKIP() << "gdcmconv not found";
  const fs::path plain = dir / "plain", deflated = dir / "deflated";
  fs::create_directories(plain);
  fs::create_directories(deflated);
  test::write_dicom_series(plain, 4, 2.0, "1.2.3.5");
  for (const auto& e : fs::directory_iterator(plain)) {
    const std::string cmd = std::string(MIPCAST_GDCMCONV) + " --deflated " + e.path().string() + " " +
                            (deflated / e.path().filename()).string();
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  }
  EXPECT_EQ(load_volume({deflated.string()}, {}).volume.dims[2], 4);
  const fs::path victim = *fs::directory_iterator(deflated);
  const std::string bytes = test::slurp(victim);
  write(victim, bytes.substr(0, bytes.size() - 40));
  expect_refused_in(deflated, victim, "cut short: its deflated data set ends");
}

// The command names the file, says how to give the spacing, and writes nothing.
TEST_F(IncompleteInputs, CommandSaysHowToOverrideTheSpacing) {
  const VoxelType& t = kTypes[3];
  const fs::path p = dir / "zero.nii";
  write(p, nifti_header(t, 0, 0, {1, 1, 0}) + voxels(t));
  const fs::path out = dir / "out.png";
  const test::RunResult r = test::run("render " + p.string() + " -o " + out.string(), dir);
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(test::error_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(p.string() + ": pixdim[3] is 0"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--spacing SX,SY,SZ overrides it"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  const test::RunResult ok = test::run("render " + p.string() + " --spacing 1,1,2 -q -o " + out.string(), dir);
  EXPECT_EQ(ok.status, 0) << ok.err;
  EXPECT_TRUE(fs::exists(out));
}

}  // namespace
