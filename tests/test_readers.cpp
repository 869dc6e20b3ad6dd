// Every reader on small files the test writes itself.
#include <gtest/gtest.h>
#include <itkGDCMImageIO.h>
#include <itkImage.h>
#include <itkMetaDataObject.h>
#include <itkNiftiImageIO.h>
#include <itkNrrdImageIO.h>
#include <signal.h>
#include <sys/resource.h>

#include <csignal>
#include <cstring>
#include <fstream>

#include "io/isolate.hpp"
#include "io/readers.hpp"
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
using test::write_dicom_series;
using test::write_itk;

Loaded load1(const std::string& path, const LoadOptions& o = {}) { return load_volume({path}, o); }

}  // namespace

TEST(Readers, MetaImageNrrdAndNiftiViaItk) {
  const auto dir = test::temp_dir("itk");
  auto img = make_itk(6, 5, 4, {0.5, 0.75, 2.0});
  const std::string files[] = {"a.mha", "b.mhd", "c.nrrd", "d.nhdr", "e.nii", "f.nii.gz"};
  for (int i = 0; i < 6; ++i) {
    const std::string path = (dir / files[i]).string();
    write_itk(img, path, i % 2 == 0);
    const Loaded l = load1(path);
    SCOPED_TRACE(path);
    EXPECT_EQ(l.volume.dims, (std::array<int64_t, 3>{6, 5, 4}));
    EXPECT_NEAR(l.volume.spacing[0], 0.5, 1e-6);
    EXPECT_NEAR(l.volume.spacing[1], 0.75, 1e-6);
    EXPECT_NEAR(l.volume.spacing[2], 2.0, 1e-6);
    EXPECT_EQ(l.volume.type, ValueType::I16);
    EXPECT_TRUE(l.volume.map.exact);
    EXPECT_EQ(l.volume.value(l.volume.at(3, 2, 1)), pattern(3, 2, 1));
    EXPECT_EQ(l.volume.value(l.volume.min_raw), pattern(0, 0, 0));
    EXPECT_EQ(l.volume.value(l.volume.max_raw), pattern(5, 4, 3));
  }
}

TEST(Readers, FlippedAndPermutedAxesAreCanonicalised) {
  const auto dir = test::temp_dir("orient");
  auto img = make_itk(6, 5, 4, {0.5, 0.75, 2.0});
  // File axis 0 runs toward Anterior (-y), axis 1 toward Superior (+z), axis 2 toward Right (-x).
  Image3::DirectionType d;
  d.Fill(0);
  d[1][0] = -1;
  d[2][1] = 1;
  d[0][2] = -1;
  img->SetDirection(d);
  const std::string path = (dir / "o.mha").string();
  write_itk(img, path, false);
  const Loaded l = load1(path);
  EXPECT_EQ(l.info.axis_to_canonical, (std::array<int, 3>{1, 2, 0}));
  EXPECT_EQ(l.info.flipped, (std::array<bool, 3>{true, false, true}));
  EXPECT_EQ(l.volume.dims, (std::array<int64_t, 3>{4, 6, 5}));
  EXPECT_NEAR(l.volume.spacing[0], 2.0, 1e-6);
  EXPECT_NEAR(l.volume.spacing[1], 0.5, 1e-6);
  EXPECT_NEAR(l.volume.spacing[2], 0.75, 1e-6);
  // Canonical (i, j, k) = file (x = 5 - j, y = k, z = 3 - i).
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 6; ++j)
      for (int k = 0; k < 5; ++k) ASSERT_EQ(l.volume.value(l.volume.at(i, j, k)), pattern(5 - j, k, 3 - i));
  EXPECT_NEAR(l.info.obliquity_deg, 0, 1e-9);
}

TEST(Readers, ObliqueDirectionIsSnappedAndReported) {
  const auto dir = test::temp_dir("oblique");
  auto img = make_itk(6, 5, 4, {1, 1, 1});
  const double a = 10 * M_PI / 180;
  Image3::DirectionType d;
  d.SetIdentity();
  d[0][0] = std::cos(a);
  d[1][0] = std::sin(a);
  d[0][1] = -std::sin(a);
  d[1][1] = std::cos(a);
  img->SetDirection(d);
  const std::string path = (dir / "o.nrrd").string();
  write_itk(img, path, false);
  const Loaded l = load1(path);
  EXPECT_NEAR(l.info.obliquity_deg, 10, 1e-3);
  EXPECT_EQ(l.info.axis_to_canonical, (std::array<int, 3>{0, 1, 2}));
  ASSERT_FALSE(l.info.warnings.empty());
}

TEST(Readers, NiftiScaleSlopeAndIntercept) {
  const auto dir = test::temp_dir("nifti");
  // A hand-made NIfTI-1 header: int16 data, scl_slope 2, scl_inter -100, sform = diag(-1, -1, 1.5) (RAS).
  char hdr[352] = {};
  auto put32 = [&](int off, int32_t v) { std::memcpy(hdr + off, &v, 4); };
  auto put16 = [&](int off, int16_t v) { std::memcpy(hdr + off, &v, 2); };
  auto putf = [&](int off, float v) { std::memcpy(hdr + off, &v, 4); };
  put32(0, 348);
  const int16_t dim[8] = {3, 4, 3, 2, 1, 1, 1, 1};
  for (int i = 0; i < 8; ++i) put16(40 + 2 * i, dim[i]);
  put16(70, 4);   // DT_INT16
  put16(72, 16);  // bitpix
  const float pixdim[8] = {1, 1, 1, 1.5, 1, 1, 1, 1};
  for (int i = 0; i < 8; ++i) putf(76 + 4 * i, pixdim[i]);
  putf(108, 352);  // vox_offset
  putf(112, 2.0f);
  putf(116, -100.0f);
  put16(254, 1);  // sform_code
  putf(280, -1);
  putf(296 + 4, -1);
  putf(312 + 8, 1.5f);
  std::memcpy(hdr + 344, "n+1", 4);
  std::string data(hdr, 352);
  for (int i = 0; i < 24; ++i) {
    const int16_t v = int16_t(i * 3);
    data.append(reinterpret_cast<const char*>(&v), 2);
  }
  const std::string path = (dir / "s.nii").string();
  std::ofstream(path, std::ios::binary) << data;
  const Loaded l = load1(path);
  EXPECT_EQ(l.volume.dims, (std::array<int64_t, 3>{4, 3, 2}));
  EXPECT_NEAR(l.volume.spacing[2], 1.5, 1e-6);
  // RAS diag(-1, -1, 1.5) is LPS identity: no flips. Physical value = stored * 2 - 100.
  EXPECT_EQ(l.info.flipped, (std::array<bool, 3>{false, false, false}));
  EXPECT_DOUBLE_EQ(l.volume.map.physical(l.volume.value(l.volume.at(1, 2, 1))), (1 + 4 * 2 + 12) * 3 * 2 - 100);
  EXPECT_TRUE(l.volume.map.exact);
}

TEST(Readers, FloatValuesAreMappedLinearly) {
  const auto dir = test::temp_dir("float");
  const std::string path = (dir / "f.mha").string();
  write_itk(test::make_float_itk(4, 4, 4, [](int x, int y, int z) { return 0.25f * float(x + 4 * y + 16 * z) - 3.0f; }),
            path, false);
  const Loaded l = load1(path);
  EXPECT_FALSE(l.volume.map.exact);
  EXPECT_NEAR(l.volume.map.physical(l.volume.value(l.volume.min_raw)), -3.0, 1e-9);
  EXPECT_NEAR(l.volume.map.physical(l.volume.value(l.volume.max_raw)), 12.75, 1e-9);
  EXPECT_NEAR(l.volume.map.physical(l.volume.value(l.volume.at(1, 2, 3))), 0.25 * (1 + 8 + 48) - 3.0, 16.0 / 65535);
}

TEST(Readers, DicomSeriesSortedByPosition) {
  const auto dir = test::temp_dir("dicom");
  write_dicom_series(dir, 6, 2.5, "1.2.826.0.1.3680043.9.9999.1");
  std::ofstream(dir / "notes.xml") << "<not dicom/>";
  const Loaded l = load1(dir.string());
  EXPECT_EQ(l.info.format, "DICOM");
  EXPECT_EQ(l.volume.dims, (std::array<int64_t, 3>{5, 4, 6}));
  EXPECT_NEAR(l.volume.spacing[2], 2.5, 1e-6);
  EXPECT_NEAR(l.volume.spacing[0], 0.5, 1e-6);
  for (int z = 0; z < 6; ++z) ASSERT_EQ(l.volume.value(l.volume.at(2, 3, z)), pattern(2, 3, z)) << z;
  EXPECT_TRUE(l.info.warnings.empty());
}

TEST(Readers, DicomSeveralSeriesPicksLargestOrGiven) {
  const auto dir = test::temp_dir("dicom2");
  write_dicom_series(dir, 4, 1.0, "1.2.826.0.1.3680043.9.9999.2");
  write_dicom_series(dir, 7, 1.0, "1.2.826.0.1.3680043.9.9999.3");
  Loaded l = load1(dir.string());
  EXPECT_EQ(l.volume.dims[2], 7);
  EXPECT_EQ(l.info.series_count, 2);
  ASSERT_FALSE(l.info.warnings.empty());
  LoadOptions o;
  o.series_uid = "1.2.826.0.1.3680043.9.9999.2";
  l = load1(dir.string(), o);
  EXPECT_EQ(l.volume.dims[2], 4);
  o.series_uid = "1.2.3";
  EXPECT_THROW(load1(dir.string(), o), Error);
}

TEST(Readers, DicomGantryTiltIsReported) {
  const auto dir = test::temp_dir("dicom3");
  write_dicom_series(dir, 5, 2.0, "1.2.826.0.1.3680043.9.9999.4", 0.5);
  const Loaded l = load1(dir.string());
  bool tilt = false;
  for (const auto& w : l.info.warnings) tilt |= w.find("gantry tilt") != std::string::npos;
  EXPECT_TRUE(tilt);
}

TEST(Readers, RawSingleFileAndSlices) {
  const auto dir = test::temp_dir("raw");
  // Big-endian uint16, 4x3x5.
  std::string all;
  fs::create_directories(dir / "slices");
  for (int z = 0; z < 5; ++z) {
    std::string slice;
    for (int y = 0; y < 3; ++y)
      for (int x = 0; x < 4; ++x) {
        const uint16_t v = uint16_t(1000 + x + 4 * y + 12 * z);
        slice.push_back(char(v >> 8));
        slice.push_back(char(v & 0xff));
      }
    all += slice;
    // Names whose plain lexical order is wrong: s.1 s.2 ... s.10 would sort s.10 first.
    std::ofstream(dir / "slices" / ("s." + std::to_string(z * 5 + 1)), std::ios::binary) << slice;
  }
  std::ofstream(dir / "v.raw", std::ios::binary) << all;
  LoadOptions o;
  o.raw_dims = std::array<int64_t, 3>{4, 3, 5};
  o.raw_type = "u16be";
  o.spacing = std::array<double, 3>{1, 1, 2};
  for (const fs::path& p : {dir / "v.raw", dir / "slices"}) {
    const Loaded l = load1(p.string(), o);
    EXPECT_EQ(l.volume.type, ValueType::U16);
    EXPECT_EQ(l.volume.spacing[2], 2.0);
    for (int z = 0; z < 5; ++z) ASSERT_EQ(l.volume.value(l.volume.at(3, 2, z)), 1000 + 3 + 8 + 12 * z) << p;
  }
  o.raw_type = "i16le";
  const Loaded l = load1((dir / "v.raw").string(), o);
  EXPECT_EQ(l.volume.type, ValueType::I16);
  o.raw_type = "u17";
  EXPECT_THROW(load1((dir / "v.raw").string(), o), Error);
  o.raw_type = "u16";
  EXPECT_THROW(load1((dir / "v.raw").string(), o), Error);
  o.raw_type = "u8";
  EXPECT_THROW(load1((dir / "v.raw").string(), o), Error);  // size mismatch
}

TEST(Readers, PhantomIsDeterministic) {
  const Loaded a = load1("phantom:40x30x20"), b = load1("phantom:40x30x20");
  EXPECT_EQ(a.volume.raw, b.volume.raw);
  EXPECT_EQ(a.volume.dims, (std::array<int64_t, 3>{40, 30, 20}));
  EXPECT_EQ(a.volume.type, ValueType::I16);
  // Air, soft tissue, bone and contrast are all present.
  EXPECT_LT(a.volume.value(a.volume.min_raw), -900);
  EXPECT_GT(a.volume.value(a.volume.max_raw), 500);
  EXPECT_THROW(load1("phantom:abc"), Error);
  EXPECT_THROW(load1("phantom:1x5x5"), Error);
}

TEST(Writers, NpyAndNrrdHoldExactValues) {
  const auto dir = test::temp_dir("writers");
  Image img;
  img.width = 3;
  img.height = 2;
  img.type = ValueType::I16;
  img.raw = {0, 1, 32768, 32769, 65535, 100};
  write_npy((dir / "a.npy").string(), img);
  std::ifstream in(dir / "a.npy", std::ios::binary);
  std::string s((std::istreambuf_iterator<char>(in)), {});
  ASSERT_EQ(s.substr(0, 6), "\x93NUMPY");
  const size_t hlen = uint8_t(s[8]) | (uint8_t(s[9]) << 8);
  EXPECT_EQ((10 + hlen) % 64, 0u);
  EXPECT_NE(s.find("'descr': '<i2'"), std::string::npos);
  EXPECT_NE(s.find("'shape': (2, 3)"), std::string::npos);
  const std::string data = s.substr(10 + hlen);
  ASSERT_EQ(data.size(), 12u);
  int16_t v[6];
  std::memcpy(v, data.data(), 12);
  EXPECT_EQ(v[0], -32768);
  EXPECT_EQ(v[2], 0);
  EXPECT_EQ(v[4], 32767);
  write_nrrd((dir / "a.nrrd").string(), img);
  std::ifstream nin(dir / "a.nrrd", std::ios::binary);
  std::string n((std::istreambuf_iterator<char>(nin)), {});
  EXPECT_NE(n.find("type: short\n"), std::string::npos);
  EXPECT_NE(n.find("sizes: 3 2\n"), std::string::npos);
  ASSERT_GE(n.size(), 12u);
  EXPECT_EQ(n.substr(n.size() - 12), data);
  // A 2-D image is not a volume: refused with a clear error.
  EXPECT_THROW(load1((dir / "a.nrrd").string()), Error);
}

TEST(Readers, IsolatedReaderTurnsACrashIntoAnError) {
  const Loaded direct = load1("phantom:9x7x5");
  const Loaded back = run_isolated("p", "test", LoadOptions{}, [&] { return direct; });
  EXPECT_EQ(back.volume.raw, direct.volume.raw);
  EXPECT_EQ(back.volume.dims, direct.volume.dims);
  EXPECT_EQ(back.info.format, direct.info.format);
  try {
    run_isolated("bad.dcm", "DICOM", LoadOptions{}, []() -> Loaded { std::abort(); });
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.dcm: malformed file: the DICOM parser stopped with signal 6"),
              std::string::npos)
        << e.what();
  }
  EXPECT_THROW(run_isolated("f", "test", LoadOptions{}, []() -> Loaded { throw Error("f: refused"); }), Error);
  // A parser that hangs (MetaIO on a negative NDims did) is stopped.
  setenv("MIPCAST_READER_TIMEOUT", "1", 1);
  try {
    run_isolated("slow.mha", "MetaImage", LoadOptions{}, []() -> Loaded {
      ::sleep(30);
      return {};
    });
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("slow.mha: malformed file: the MetaImage parser did not finish within 1 s"),
              std::string::npos)
        << e.what();
  }
  unsetenv("MIPCAST_READER_TIMEOUT");
}

TEST(Writers, ExportedVolumeReadsBackExactly) {
  const auto dir = test::temp_dir("export");
  const Loaded a = load1("phantom:19x13x11");
  write_nrrd_volume((dir / "v.nrrd").string(), a.volume);
  const Loaded b = load1((dir / "v.nrrd").string());
  EXPECT_EQ(b.volume.dims, a.volume.dims);
  EXPECT_EQ(b.volume.type, a.volume.type);
  EXPECT_EQ(b.volume.raw, a.volume.raw);
  EXPECT_EQ(b.info.axis_to_canonical, (std::array<int, 3>{0, 1, 2}));
}

// A failure while writing (here: the file size limit, as a full disk would) leaves the old file as it was
// and no temporary file behind.
TEST(Writers, FailedWriteKeepsTheOldFile) {
  const auto dir = test::temp_dir("atomic");
  const fs::path out = dir / "a.png";
  write_file_atomic(out.string(), "old contents");
  Image img;
  img.width = img.height = 300;
  img.type = ValueType::U16;
  img.raw.resize(300 * 300);
  for (size_t i = 0; i < img.raw.size(); ++i) img.raw[i] = uint16_t(i * 2654435761u >> 16);
  struct rlimit old_limit;
  getrlimit(RLIMIT_FSIZE, &old_limit);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit small = old_limit;
  small.rlim_cur = 4096;
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  bool failed = false;
  try {
    write_npy(out.string(), img);
  } catch (const Error& e) {
    failed = true;
    EXPECT_NE(std::string(e.what()).find(out.string()), std::string::npos) << e.what();
  }
  setrlimit(RLIMIT_FSIZE, &old_limit);
  std::signal(SIGXFSZ, old_handler);
  EXPECT_TRUE(failed);
  EXPECT_EQ(test::slurp(out), "old contents");
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path(), out) << "left behind: " << e.path();
  // On success the file is replaced.
  write_npy(out.string(), img);
  EXPECT_EQ(fs::file_size(out), 128u + 300 * 300 * 2);
}

TEST(Readers, InputFilesAreNotModified) {
  const auto dir = test::temp_dir("readonly");
  const std::string path = (dir / "v.nii.gz").string();
  write_itk(make_itk(6, 5, 4, {1, 1, 1}), path, true);
  const std::string before = test::slurp(path);
  const auto mtime = fs::last_write_time(path);
  for (int i = 0; i < 2; ++i) load1(path);
  EXPECT_EQ(test::slurp(path), before);
  EXPECT_EQ(fs::last_write_time(path), mtime);
}

TEST(Readers, DicomElementLengthsAreCheckedBeforeParsing) {
  const auto dir = test::temp_dir("dicomlen");
  write_dicom_series(dir, 3, 1.0, "1.2.826.0.1.3680043.9.9999.5");
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  // Declare a huge length for the first element after the file meta information.
  std::string bytes = test::slurp(files[0]);
  size_t pos = 132;
  while (bytes[pos] == 2 && bytes[pos + 1] == 0) {
    const std::string vr = bytes.substr(pos + 4, 2);
    const bool long_form = vr == "OB" || vr == "UN" || vr == "SQ" || vr == "UT";
    const uint32_t len = long_form ? uint32_t(uint8_t(bytes[pos + 8]) | uint8_t(bytes[pos + 9]) << 8)
                                   : uint32_t(uint8_t(bytes[pos + 6]) | uint8_t(bytes[pos + 7]) << 8);
    pos += (long_form ? 12 : 8) + len;
  }
  bytes[pos + 4] = char(0xF0);  // implicit VR: the 32-bit length follows the tag
  bytes[pos + 5] = char(0xFF);
  bytes[pos + 6] = char(0xFF);
  bytes[pos + 7] = char(0x7F);
  std::ofstream(files[0], std::ios::binary | std::ios::trunc) << bytes;
  try {
    load1(dir.string());
    ADD_FAILURE() << "a corrupt length was accepted";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(files[0].string() + ": malformed DICOM: element (0008,"), std::string::npos) << m;
    EXPECT_NE(m.find("declares 2147483632 bytes"), std::string::npos) << m;
  }
}

namespace {

// Converts `v` (file order, dims d, identity orientation) slice by slice, counting slice reads.
template <class T>
Volume convert_slices(const std::vector<T>& v, const std::array<int64_t, 3>& d, LoadInfo& info, int& reads) {
  info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  snap_orientation(info);
  const size_t per = size_t(d[0] * d[1]);
  Volume out;
  reads = 0;
  slices_to_volume<T>(
      [&](int64_t z, T* scratch) {
        ++reads;
        std::copy(v.begin() + ptrdiff_t(per * size_t(z)), v.begin() + ptrdiff_t(per * size_t(z + 1)), scratch);
        return scratch;
      },
      d, {1, 1, 1}, info, out);
  return out;
}

}  // namespace

TEST(Readers, SliceWiseConversionKeepsExactValues) {
  const std::array<int64_t, 3> d{3, 2, 4};
  int reads = 0;
  {  // uint16 over the whole range: one pass, raw = value
    std::vector<uint16_t> v(24);
    for (size_t i = 0; i < v.size(); ++i) v[i] = uint16_t(i * 2849 % 65536);
    v[5] = 65535;
    v[7] = 40000;
    LoadInfo info;
    const Volume out = convert_slices(v, d, info, reads);
    EXPECT_EQ(out.type, ValueType::U16);
    EXPECT_EQ(reads, 4);
    EXPECT_EQ(out.raw, v);
  }
  {  // int16 with negatives: one pass, raw = value + 32768
    std::vector<int16_t> v(24);
    for (size_t i = 0; i < v.size(); ++i) v[i] = int16_t(int(i) * 2731 - 32768);
    LoadInfo info;
    const Volume out = convert_slices(v, d, info, reads);
    EXPECT_EQ(out.type, ValueType::I16);
    EXPECT_EQ(reads, 4);
    for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(out.value(out.raw[i]), v[i]);
  }
  {  // 32-bit integers that fit int16 (DICOM after rescaling): exact
    std::vector<int32_t> v(24);
    for (size_t i = 0; i < v.size(); ++i) v[i] = int32_t(i) * 200 - 2048;
    LoadInfo info;
    const Volume out = convert_slices(v, d, info, reads);
    EXPECT_EQ(out.type, ValueType::I16);
    EXPECT_TRUE(out.map.exact);
    for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(out.value(out.raw[i]), v[i]);
  }
  {  // integral floats with a NaN: exact, the NaN takes the minimum, one warning
    std::vector<float> v(24);
    for (size_t i = 0; i < v.size(); ++i) v[i] = float(i) * 3.0f - 10.0f;
    v[9] = std::numeric_limits<float>::quiet_NaN();
    LoadInfo info;
    const Volume out = convert_slices(v, d, info, reads);
    EXPECT_EQ(out.type, ValueType::I16);
    ASSERT_EQ(info.warnings.size(), 1u);
    for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(out.value(out.raw[i]), i == 9 ? -10 : int(v[i]));
  }
  {  // a range wider than 16 bits: mapped linearly, after a second pass for the values
    std::vector<int32_t> v(24);
    for (size_t i = 0; i < v.size(); ++i) v[i] = int32_t(i) * 10000 - 100000;
    LoadInfo info;
    const Volume out = convert_slices(v, d, info, reads);
    EXPECT_FALSE(out.map.exact);
    EXPECT_EQ(reads, 8);
    EXPECT_EQ(out.raw.front(), 0);
    EXPECT_EQ(out.raw.back(), 65535);
  }
}

TEST(Readers, FilesCutShortAreRefused) {
  // ITK reads a short file's missing voxels as zeros without a word: the reader checks the data's extent first.
  const auto dir = test::temp_dir("cut");
  for (const std::string name : {"v.nii", "v.mha", "v.mhd", "v.nrrd", "v.nhdr"}) {
    const fs::path p = dir / name;
    test::write_itk(test::make_itk(6, 5, 8, {1, 1, 1}), p.string(), false);
    const fs::path raw = dir / "v.raw", data = fs::exists(raw) ? raw : p;
    ASSERT_NO_THROW(load_volume({p.string()}, {})) << name;
    fs::resize_file(data, fs::file_size(data) - 3);
    try {
      load_volume({p.string()}, {});
      ADD_FAILURE() << name << ": loaded";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(p.string() + ": cut short: slices 0..7"), std::string::npos) << e.what();
    }
    for (const auto& f : fs::directory_iterator(dir)) fs::remove(f.path());
  }
  fs::remove_all(dir);
}

TEST(Readers, DicomPixelDataShorterThanItsHeaderSaysIsRefused) {
  // The last element, pixel data, cut to half with its length: every element fits the file, the pixels do not.
  const auto dir = test::temp_dir("dicompix");
  write_dicom_series(dir, 3, 1.0, "1.2.826.0.1.3680043.9.9999.6");
  const fs::path f = *fs::directory_iterator(dir);
  std::string b = test::slurp(f);
  const size_t tag = b.rfind(std::string("\xe0\x7f\x10\x00", 4));
  ASSERT_NE(tag, std::string::npos);
  const size_t len_at = b.compare(tag + 4, 2, "OW") == 0 || b.compare(tag + 4, 2, "OB") == 0 ? tag + 8 : tag + 4;
  uint32_t n;
  std::memcpy(&n, b.data() + len_at, 4);
  ASSERT_EQ(len_at + 4 + n, b.size());
  n /= 2;
  std::memcpy(b.data() + len_at, &n, 4);
  b.resize(len_at + 4 + n);
  std::ofstream(f, std::ios::binary | std::ios::trunc) << b;
  try {
    load1(dir.string());
    ADD_FAILURE() << "short pixel data was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(f.string() + ": malformed DICOM: element (7fe0,0010)"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("holds 20 bytes, but 4x5 pixels of 16 bits need 40"), std::string::npos)
        << e.what();
  }
  fs::remove_all(dir);
}

TEST(Readers, DicomFrameCountDoesNotWrapThePixelDataCheck) {
  // Number of Frames 2^58: 4x5 pixels of 16 bits times that is 5 * 2^64 bits, which a 64-bit product wrapped to 0,
  // so that the pixel data of one frame passed for all of them.
  const auto dir = test::temp_dir("dicomframes");
  write_dicom_series(dir, 2, 1.0, "1.2.826.0.1.3680043.9.9999.6");
  const fs::path f = *fs::directory_iterator(dir);
  std::string b = test::slurp(f);
  ASSERT_EQ(b.compare(128, 4, "DICM"), 0);
  const size_t rows = b.find(std::string("\x28\x00\x10\x00\x02\x00\x00\x00", 8), 132);  // implicit VR
  ASSERT_NE(rows, std::string::npos);
  const std::string count = "288230376151711744";  // 2^58, an even length
  b.insert(rows, std::string("\x28\x00\x08\x00\x12\x00\x00\x00", 8) + count);
  std::ofstream(f, std::ios::binary | std::ios::trunc) << b;
  try {
    check_dicom_file(f.string());
    ADD_FAILURE() << "pixel data of one frame were accepted for 2^58 frames";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("4x5 pixels of 16 bits in " + count + " frames need more than 2^61"),
              std::string::npos)
        << e.what();
  }
  fs::remove_all(dir);
}

namespace {

// What a reader of mipcast's own gives against ITK's reading of the same file: the same volume and description.
void expect_same_load(const Loaded& l, const Loaded& itk) {
  EXPECT_EQ(l.volume.raw, itk.volume.raw);
  EXPECT_EQ(l.volume.dims, itk.volume.dims);
  EXPECT_EQ(l.volume.spacing, itk.volume.spacing);
  EXPECT_EQ(l.volume.type, itk.volume.type);
  EXPECT_EQ(l.volume.map.slope, itk.volume.map.slope);
  EXPECT_EQ(l.volume.map.intercept, itk.volume.map.intercept);
  EXPECT_EQ(l.volume.map.exact, itk.volume.map.exact);
  EXPECT_EQ(l.volume.min_raw, itk.volume.min_raw);
  EXPECT_EQ(l.volume.max_raw, itk.volume.max_raw);
  EXPECT_EQ(l.info.warnings, itk.info.warnings);
  EXPECT_EQ(l.info.stored_type, itk.info.stored_type);
  EXPECT_EQ(l.info.direction, itk.info.direction);
  EXPECT_EQ(l.place.origin, itk.place.origin);
  EXPECT_EQ(l.place.whole_dims, itk.place.whole_dims);
}

}  // namespace

// The voxels of uncompressed NIfTI, NRRD and MetaImage files, read by mipcast itself (read_voxel_plan), against ITK's
// reading of them: the same volume and description, bit for bit, whole and in parts, in each byte order.
TEST(Readers, PlainVoxelsReadByMipcastAsByItk) {
  const auto dir = test::temp_dir("plain_voxels");
  auto img = make_itk(7, 5, 6, {0.5, 0.75, 2.0});
  auto flt = test::make_float_itk(7, 5, 6, [](int x, int y, int z) { return 0.25f * float(x * y - z); });
  std::vector<std::string> files;
  for (const std::string f : {"a.mha", "b.mhd", "c.nrrd", "d.nhdr", "e.nii"}) {
    write_itk(img, (dir / f).string(), false);
    write_itk(flt, (dir / ("float_" + f)).string(), false);
    files.push_back(f);
    files.push_back("float_" + f);
  }
  // Big-endian data: a MetaImage and a NRRD header over the same bytes swapped.
  {
    std::string raw;
    for (int z = 0; z < 6; ++z)
      for (int y = 0; y < 5; ++y)
        for (int x = 0; x < 7; ++x) {
          const uint16_t v = uint16_t(pattern(x, y, z));
          raw += char(v >> 8), raw += char(v & 0xff);
        }
    std::ofstream(dir / "be.raw", std::ios::binary) << raw;
    std::ofstream(dir / "be.mhd") << "ObjectType = Image\nNDims = 3\nDimSize = 7 5 6\nElementSpacing = 1 1 2\n"
                                     "ElementType = MET_SHORT\nElementByteOrderMSB = True\nElementDataFile = be.raw\n";
    std::ofstream(dir / "be.nhdr") << "NRRD0004\ntype: short\ndimension: 3\nsizes: 7 5 6\nspacings: 1 1 2\n"
                                      "endian: big\nencoding: raw\ndata file: be.raw\n";
    files.push_back("be.mhd");
    files.push_back("be.nhdr");
  }
  const auto format = [](const std::string& f) {
    if (f.find(".nii") != std::string::npos) return "NIfTI";
    if (f.find(".nrrd") != std::string::npos || f.find(".nhdr") != std::string::npos) return "NRRD";
    return "MetaImage";
  };
  for (const auto& f : files) {
    const std::string path = (dir / f).string();
    for (int part = 0; part < 3; ++part) {
      SCOPED_TRACE(f + " part " + std::to_string(part));
      LoadOptions opt;
      if (part == 1) opt.part = [](const std::array<int64_t, 3>&, int) { return std::array<int64_t, 2>{0, 2}; };
      if (part == 2) opt.part = [](const std::array<int64_t, 3>&, int) { return std::array<int64_t, 2>{3, 5}; };
      if (part && f.rfind("float_", 0) == 0) continue;  // parts need integer data
      VoxelPlan plan;
      Loaded planned = read_itk_file(path, format(f), opt, &plan);
      ASSERT_FALSE(plan.file.empty()) << "ITK read the voxels";
      read_voxel_plan(plan, planned, opt);
      const Loaded itk = read_itk_file(path, format(f), opt);
      const Loaded loaded = load1(path, opt);
      expect_same_load(planned, itk);
      expect_same_load(loaded, itk);
    }
  }
  // A rescaled NIfTI is left to ITK (its values are not the stored ones).
  {
    const std::string path = (dir / "e.nii").string();
    std::fstream nii(path, std::ios::in | std::ios::out | std::ios::binary);
    const float slope = 2, inter = 1;
    nii.seekp(112);
    nii.write(reinterpret_cast<const char*>(&slope), 4);
    nii.write(reinterpret_cast<const char*>(&inter), 4);
    nii.close();
    VoxelPlan plan;
    const Loaded l = read_itk_file(path, "NIfTI", {}, &plan);
    EXPECT_TRUE(plan.file.empty());
    EXPECT_EQ(l.volume.value(l.volume.at(3, 2, 1)), 2 * pattern(3, 2, 1) + 1);
  }
  fs::remove_all(dir);
}

// A whole gzip NIfTI of plain voxels: the parent decompresses it in one stream into place, with the volume, geometry
// and warnings ITK gives; a short or corrupt stream is an error naming the file.
TEST(Readers, GzipNiftiStreamedAsByItk) {
  const auto dir = test::temp_dir("gzip_nifti");
  write_itk(make_itk(7, 5, 6, {0.5, 0.75, 2.0}), (dir / "a.nii.gz").string(), true);
  write_itk(test::make_float_itk(7, 5, 6, [](int x, int y, int z) { return 0.25f * float(x * y - z); }),
            (dir / "f.nii.gz").string(), true);
  for (const std::string f : {"a.nii.gz", "f.nii.gz"}) {
    SCOPED_TRACE(f);
    const std::string path = (dir / f).string();
    VoxelPlan plan;
    Loaded planned = read_itk_file(path, "NIfTI", {}, &plan);
    ASSERT_EQ(plan.compression, "gzip") << "ITK read the voxels";
    read_voxel_plan(plan, planned, {});
    const Loaded itk = read_itk_file(path, "NIfTI", {});
    const Loaded loaded = load1(path);
    expect_same_load(planned, itk);
    expect_same_load(loaded, itk);
  }
  // A part is read through ITK.
  LoadOptions part;
  part.part = [](const std::array<int64_t, 3>&, int) { return std::array<int64_t, 2>{1, 3}; };
  VoxelPlan plan;
  read_itk_file((dir / "a.nii.gz").string(), "NIfTI", part, &plan);
  EXPECT_TRUE(plan.file.empty());
  // Cut within the voxels, and one byte of the stored CRC changed (a volume larger than ITK's header read).
  write_itk(make_itk(64, 64, 64, {1, 1, 1}), (dir / "big.nii.gz").string(), true);
  const std::string bytes = test::slurp(dir / "big.nii.gz");
  std::ofstream(dir / "cut.nii.gz", std::ios::binary) << bytes.substr(0, bytes.size() - 60);
  std::string crc = bytes;
  crc[crc.size() - 6] = char(crc[crc.size() - 6] ^ 1);
  std::ofstream(dir / "crc.nii.gz", std::ios::binary) << crc;
  for (const auto& [f, needle] : {std::pair<std::string, std::string>{"cut.nii.gz", "cut short"},
                                  std::pair<std::string, std::string>{"crc.nii.gz", "corrupt gzip data"}}) {
    const std::string path = (dir / f).string();
    try {
      load1(path);
      ADD_FAILURE() << f << " loaded";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(path + ": "), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  }
  fs::remove_all(dir);
}
