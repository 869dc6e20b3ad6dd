// DICOM as PACS export it: every transfer syntax mipcast reads, and enhanced multi-frame objects, against the
// uncompressed single-frame series they come from. The test writes small series with GDCM's API, converts them
// with GDCM's gdcmconv (libgdcm-tools; the tests skip without it) and compares the volumes voxel for voxel and
// their geometry; real CT slices too when ../shared/datasets is there.
#include <gdcmImageChangeTransferSyntax.h>
#include <gdcmImageReader.h>
#include <gdcmImageWriter.h>
#include <gdcmReader.h>
#include <gdcmRescaler.h>
#include <gdcmSequenceOfItems.h>
#include <gdcmWriter.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <numeric>

#include "cli_util.hpp"
#include "io/itk_types.hpp"
#include "io/readers.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "sample_files.hpp"
#include "test_util.hpp"

using namespace mipcast;
namespace fs = std::filesystem;

namespace {

// ---- gdcmconv ----

std::string gdcmconv() {
  static const std::string path = [] {
    std::error_code ec;
    if (fs::exists(MIPCAST_GDCMCONV, ec)) return std::string(MIPCAST_GDCMCONV);
    for (const char* dir : {"/usr/bin", "/usr/local/bin"})
      if (fs::exists(fs::path(dir) / "gdcmconv", ec)) return (fs::path(dir) / "gdcmconv").string();
    return std::string();
  }();
  return path;
}

#define REQUIRE_GDCMCONV() \
  if (gdcmconv().empty()) GTEST_SKIP() << "gdcmconv not found (Debian libgdcm-tools, scripts/install-deps.sh)"

// Converts every file of `from` into `to` with gdcmconv `args`.
void convert_dir(const fs::path& from, const fs::path& to, const std::string& args) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(from)) {
    const std::string cmd = gdcmconv() + " --quiet " + args + " '" + e.path().string() + "' '" +
                            (to / e.path().filename()).string() + "' >/dev/null 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  }
}

// ---- writing DICOM with GDCM's API ----

void put(gdcm::DataSet& ds, uint16_t g, uint16_t e, gdcm::VR vr, std::string v) {
  if (v.size() % 2) v += vr == gdcm::VR::UI ? '\0' : ' ';
  gdcm::DataElement de(gdcm::Tag(g, e));
  de.SetVR(vr);
  de.SetByteValue(v.data(), uint32_t(v.size()));
  ds.Replace(de);
}
void put_us(gdcm::DataSet& ds, uint16_t g, uint16_t e, uint16_t v) {
  const char b[2] = {char(v & 0xff), char(v >> 8)};
  gdcm::DataElement de(gdcm::Tag(g, e));
  de.SetVR(gdcm::VR::US);
  de.SetByteValue(b, 2);
  ds.Replace(de);
}
std::string ds_list(std::initializer_list<double> v) {
  std::ostringstream o;
  o.precision(10);
  for (auto it = v.begin(); it != v.end(); ++it) o << (it == v.begin() ? "" : "\\") << *it;
  return o.str();
}
void put_sequence(gdcm::DataSet& ds, uint16_t g, uint16_t e, const std::vector<gdcm::DataSet>& items) {
  gdcm::SmartPointer<gdcm::SequenceOfItems> sq = new gdcm::SequenceOfItems;
  sq->SetLengthToUndefined();
  for (const auto& d : items) {
    gdcm::Item it;
    it.SetVLToUndefined();
    it.SetNestedDataSet(d);
    sq->AddItem(it);
  }
  gdcm::DataElement de(gdcm::Tag(g, e));
  de.SetVR(gdcm::VR::SQ);
  de.SetValue(*sq);
  de.SetVLToUndefined();
  ds.Replace(de);
}
// A data set holding one element.
gdcm::DataSet holding(uint16_t g, uint16_t e, gdcm::VR vr, const std::string& v) {
  gdcm::DataSet d;
  put(d, g, e, vr, v);
  return d;
}

// A synthetic series: slices of nx x ny pixels in plane (row, col), slice k at origin + k dz normal.
struct Series {
  int nx = 33, ny = 29, nz = 5;
  std::array<double, 3> row{1, 0, 0}, col{0, 1, 0};
  double row_spacing = 0.8, col_spacing = 0.6;  // Pixel Spacing: between rows, between columns
  std::array<double, 3> origin{-10, 20, 30};
  double dz = 1.25;
  int bits_allocated = 16, bits_stored = 16;
  bool is_signed = true;
  bool noisy = true;             // a quarter of the pixels random over the whole range (the codecs' worst case)
  bool unused_bits_set = false;  // the bits above Bits Stored of some pixels set, as some scanners leave them
  double slope = 1, intercept = 0;
  std::string modality = "CT";
  std::string series_uid = "1.2.826.0.1.3680043.9.9999.100";

  std::array<double, 3> normal() const {
    return {row[1] * col[2] - row[2] * col[1], row[2] * col[0] - row[0] * col[2], row[0] * col[1] - row[1] * col[0]};
  }
  std::array<double, 3> position(int k) const {
    const auto n = normal();
    return {origin[0] + k * dz * n[0], origin[1] + k * dz * n[1], origin[2] + k * dz * n[2]};
  }
  // Stored value of pixel (x, y) of slice k: a ramp over the whole range, some pixels random, the extremes.
  int stored(int x, int y, int k) const {
    const int lo = is_signed ? -(1 << (bits_stored - 1)) : 0,
              hi = is_signed ? (1 << (bits_stored - 1)) - 1 : (1 << bits_stored) - 1;
    uint32_t h = (uint32_t(x) * 73856093u) ^ (uint32_t(y) * 19349663u) ^ (uint32_t(k) * 83492791u);
    h *= 2654435761u;
    if (x == 0 && y == 0) return lo;
    if (x == nx - 1 && y == ny - 1) return hi;
    if (noisy && h % 4 == 0) return lo + int((h >> 8) % uint32_t(hi - lo + 1));
    const double ramp = double(x + 2 * y + 3 * k) / double(nx + 2 * ny + 3 * nz);
    return lo + int(ramp * (hi - lo));
  }
  std::string pixel_bytes(int k) const {
    std::string b;
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x) {
        int v = stored(x, y, k);
        if (unused_bits_set && bits_stored < bits_allocated && (x + y + k) % 3 == 0)
          v = (v & ((1 << bits_stored) - 1)) | (0x5a5a << bits_stored);
        b += char(v & 0xff);
        if (bits_allocated == 16) b += char((v >> 8) & 0xff);
      }
    return b;
  }
  std::string sop_class(bool enhanced) const {
    if (modality == "MR") return enhanced ? "1.2.840.10008.5.1.4.1.1.4.1" : "1.2.840.10008.5.1.4.1.1.4";
    return enhanced ? "1.2.840.10008.5.1.4.1.1.2.1" : "1.2.840.10008.5.1.4.1.1.2";
  }
};

// The elements every image of the series has: patient, study, series, image pixel module (no frames, no planes).
void common(gdcm::DataSet& ds, const Series& s, bool enhanced, const std::string& instance) {
  put(ds, 0x0008, 0x0016, gdcm::VR::UI, s.sop_class(enhanced));
  put(ds, 0x0008, 0x0018, gdcm::VR::UI, instance);
  put(ds, 0x0008, 0x0060, gdcm::VR::CS, s.modality);
  put(ds, 0x0010, 0x0020, gdcm::VR::LO, "MIPCAST-TEST");
  put(ds, 0x0020, 0x000D, gdcm::VR::UI, "1.2.826.0.1.3680043.9.9999.1000");
  put(ds, 0x0020, 0x000E, gdcm::VR::UI, s.series_uid);
  put(ds, 0x0020, 0x0052, gdcm::VR::UI, "1.2.826.0.1.3680043.9.9999.1001");
  put_us(ds, 0x0028, 0x0002, 1);
  put(ds, 0x0028, 0x0004, gdcm::VR::CS, "MONOCHROME2");
  put_us(ds, 0x0028, 0x0010, uint16_t(s.ny));
  put_us(ds, 0x0028, 0x0011, uint16_t(s.nx));
  put_us(ds, 0x0028, 0x0100, uint16_t(s.bits_allocated));
  put_us(ds, 0x0028, 0x0101, uint16_t(s.bits_stored));
  put_us(ds, 0x0028, 0x0102, uint16_t(s.bits_stored - 1));
  put_us(ds, 0x0028, 0x0103, s.is_signed ? 1 : 0);
}

void write_file(const fs::path& path, gdcm::DataSet ds, const std::string& pixels, int bits_allocated) {
  gdcm::DataElement px(gdcm::Tag(0x7fe0, 0x0010));
  px.SetVR(bits_allocated == 8 ? gdcm::VR::OB : gdcm::VR::OW);
  px.SetByteValue(pixels.data(), uint32_t(pixels.size()));
  ds.Replace(px);
  gdcm::Writer w;
  w.SetFileName(path.c_str());
  w.GetFile().SetDataSet(ds);
  w.GetFile().GetHeader().SetDataSetTransferSyntax(gdcm::TransferSyntax::ExplicitVRLittleEndian);
  w.SetCheckFileMetaInformation(true);
  ASSERT_TRUE(w.Write()) << path;
}

std::string instance_uid(const Series& s, int k) { return s.series_uid + "." + std::to_string(k + 1); }

// One CT or MR Image Storage file per slice, named in reverse order of position.
void write_series(const fs::path& dir, const Series& s) {
  fs::create_directories(dir);
  for (int k = 0; k < s.nz; ++k) {
    gdcm::DataSet ds;
    common(ds, s, false, instance_uid(s, k));
    const auto p = s.position(k);
    put(ds, 0x0020, 0x0013, gdcm::VR::IS, std::to_string(k + 1));
    put(ds, 0x0020, 0x0032, gdcm::VR::DS, ds_list({p[0], p[1], p[2]}));
    put(ds, 0x0020, 0x0037, gdcm::VR::DS, ds_list({s.row[0], s.row[1], s.row[2], s.col[0], s.col[1], s.col[2]}));
    put(ds, 0x0028, 0x0030, gdcm::VR::DS, ds_list({s.row_spacing, s.col_spacing}));
    put(ds, 0x0018, 0x0050, gdcm::VR::DS, ds_list({s.dz}));
    if (s.slope != 1 || s.intercept != 0) {
      put(ds, 0x0028, 0x1052, gdcm::VR::DS, ds_list({s.intercept}));
      put(ds, 0x0028, 0x1053, gdcm::VR::DS, ds_list({s.slope}));
    }
    write_file(dir / (std::string("s") += std::to_string(s.nz - k) + ".dcm"), ds, s.pixel_bytes(k), s.bits_allocated);
  }
}

// How to spoil a multi-frame object, for the tests of the objects mipcast refuses.
enum class Spoil { None, SamePosition, Orientation, Rescale, MissingFrameGroup };

// The same slices as one enhanced CT or MR object, frames in the order `order` (slice indices), the plane positions
// per frame and orientation, pixel measures and rescale shared.
void write_multiframe(const fs::path& path, const Series& s, const std::vector<int>& order, Spoil spoil = Spoil::None) {
  gdcm::DataSet ds;
  common(ds, s, true, s.series_uid + ".99");
  put(ds, 0x0028, 0x0008, gdcm::VR::IS, std::to_string(order.size()));
  put(ds, 0x0008, 0x0008, gdcm::VR::CS, "ORIGINAL\\PRIMARY\\AXIAL");
  gdcm::DataSet shared;
  const std::string iop = ds_list({s.row[0], s.row[1], s.row[2], s.col[0], s.col[1], s.col[2]});
  put_sequence(shared, 0x0028, 0x9110, {[&] {
                 gdcm::DataSet d = holding(0x0028, 0x0030, gdcm::VR::DS, ds_list({s.row_spacing, s.col_spacing}));
                 put(d, 0x0018, 0x0050, gdcm::VR::DS, ds_list({s.dz}));
                 return d;
               }()});
  if (spoil != Spoil::Orientation) put_sequence(shared, 0x0020, 0x9116, {holding(0x0020, 0x0037, gdcm::VR::DS, iop)});
  const auto rescale = [&](double slope) {
    gdcm::DataSet d = holding(0x0028, 0x1052, gdcm::VR::DS, ds_list({s.intercept}));
    put(d, 0x0028, 0x1053, gdcm::VR::DS, ds_list({slope}));
    put(d, 0x0028, 0x1054, gdcm::VR::LO, s.modality == "CT" ? "HU" : "US");
    return d;
  };
  if (spoil != Spoil::Rescale) put_sequence(shared, 0x0028, 0x9145, {rescale(s.slope)});
  put_sequence(ds, 0x5200, 0x9229, {shared});
  std::vector<gdcm::DataSet> frames;
  std::string pixels;
  for (size_t f = 0; f < order.size(); ++f) {
    const int k = order[f];
    auto p = s.position(spoil == Spoil::SamePosition && f == 1 ? order[0] : k);
    gdcm::DataSet frame;
    put_sequence(frame, 0x0020, 0x9113, {holding(0x0020, 0x0032, gdcm::VR::DS, ds_list({p[0], p[1], p[2]}))});
    if (spoil == Spoil::Orientation) {
      const std::string tilted =
          ds_list({s.row[0], s.row[1], s.row[2], s.col[0], s.col[1] + (f == 2 ? 0.1 : 0), s.col[2]});
      put_sequence(frame, 0x0020, 0x9116, {holding(0x0020, 0x0037, gdcm::VR::DS, tilted)});
    }
    if (spoil == Spoil::Rescale) put_sequence(frame, 0x0028, 0x9145, {rescale(f == 2 ? 2 * s.slope : s.slope)});
    frames.push_back(frame);
    pixels += s.pixel_bytes(k);
  }
  if (spoil == Spoil::MissingFrameGroup) frames.pop_back();
  put_sequence(ds, 0x5200, 0x9230, frames);
  write_file(path, ds, pixels, s.bits_allocated);
}

// The transfer syntax UID in a file's meta information.
std::string syntax_of(const fs::path& f) {
  gdcm::Reader r;
  r.SetFileName(f.c_str());
  if (!r.Read()) return "";
  const char* uid = gdcm::TransferSyntax::GetTSString(r.GetFile().GetHeader().GetDataSetTransferSyntax());
  return uid ? uid : "";
}

// Explicit VR big endian (retired; gdcmconv has no option for it): GDCM's API.
void to_big_endian(const fs::path& from, const fs::path& to) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(from)) {
    gdcm::ImageReader r;
    r.SetFileName(e.path().c_str());
    ASSERT_TRUE(r.Read()) << e.path();
    gdcm::ImageChangeTransferSyntax change;
    change.SetTransferSyntax(gdcm::TransferSyntax::ExplicitVRBigEndian);
    change.SetInput(r.GetImage());
    ASSERT_TRUE(change.Change()) << e.path();
    gdcm::ImageWriter w;
    w.SetFileName((to / e.path().filename()).c_str());
    w.SetFile(r.GetFile());
    w.SetImage(change.GetOutput());
    ASSERT_TRUE(w.Write()) << e.path();
  }
}

// Rewrites the file meta information of a Part 10 file with another transfer syntax UID, the data set untouched.
void retag(const fs::path& from, const fs::path& to, const std::string& uid) {
  const std::string b = test::slurp(from);
  ASSERT_EQ(b.compare(128, 4, "DICM"), 0) << from;
  auto u16 = [&](size_t p) { return uint16_t(uint8_t(b[p]) | uint8_t(b[p + 1]) << 8); };
  auto u32 = [&](size_t p) { return uint32_t(u16(p)) | uint32_t(u16(p + 2)) << 16; };
  std::string meta;
  size_t pos = 132;
  while (pos + 8 <= b.size() && u16(pos) == 0x0002) {
    const uint16_t elem = u16(pos + 2);
    const std::string vr = b.substr(pos + 4, 2);
    const bool long_form = vr == "OB" || vr == "OW" || vr == "UN" || vr == "SQ" || vr == "UT";
    const size_t head = long_form ? 12 : 8, len = long_form ? u32(pos + 8) : u16(pos + 6);
    std::string value = b.substr(pos + head, len);
    if (elem == 0x0010) value = uid + (uid.size() % 2 ? std::string(1, '\0') : "");
    if (elem != 0x0000) {
      std::string h = b.substr(pos, head);
      if (long_form)
        for (int i = 0; i < 4; ++i) h[8 + i] = char((value.size() >> (8 * i)) & 0xff);
      else
        h[6] = char(value.size() & 0xff), h[7] = char(value.size() >> 8);
      meta += h + value;
    }
    pos += head + len;
  }
  std::string group_length = std::string("\x02\x00\x00\x00UL\x04\x00", 8);
  for (int i = 0; i < 4; ++i) group_length += char((meta.size() >> (8 * i)) & 0xff);
  std::ofstream(to, std::ios::binary) << b.substr(0, 132) << group_length << meta << b.substr(pos);
}

void retag_dir(const fs::path& from, const fs::path& to, const std::string& uid) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(from)) retag(e.path(), to / e.path().filename(), uid);
}

// ---- comparing loads ----

Loaded load1(const fs::path& p) { return load_volume({p.string()}, LoadOptions{}); }

// The geometry and values of `b` are those of `a`; the voxels too when `exact`.
void expect_same_volume(const Loaded& a, const Loaded& b, const std::string& what, bool exact = true) {
  EXPECT_EQ(a.volume.dims, b.volume.dims) << what;
  EXPECT_EQ(a.volume.spacing, b.volume.spacing) << what;
  EXPECT_EQ(a.volume.type, b.volume.type) << what;
  EXPECT_EQ(a.volume.map.slope, b.volume.map.slope) << what;
  EXPECT_EQ(a.volume.map.intercept, b.volume.map.intercept) << what;
  EXPECT_EQ(a.volume.map.exact, b.volume.map.exact) << what;
  // Not info.stored_type: gdcmconv --j2k writes 12-bit data with Bits Stored 16, which ITK then reads into int.
  EXPECT_EQ(a.info.dims_as_read, b.info.dims_as_read) << what;
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(a.info.spacing_as_read[i], b.info.spacing_as_read[i], 1e-9) << what;
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(a.info.direction[i][j], b.info.direction[i][j], 1e-9) << what;
  }
  EXPECT_EQ(a.info.axis_to_canonical, b.info.axis_to_canonical) << what;
  EXPECT_EQ(a.info.flipped, b.info.flipped) << what;
  EXPECT_NEAR(a.info.obliquity_deg, b.info.obliquity_deg, 1e-9) << what;
  EXPECT_EQ(a.info.slice_count, b.info.slice_count) << what;
  if (!exact) return;
  EXPECT_EQ(a.volume.min_raw, b.volume.min_raw) << what;
  EXPECT_EQ(a.volume.max_raw, b.volume.max_raw) << what;
  ASSERT_EQ(a.volume.raw.size(), b.volume.raw.size()) << what;
  size_t diff = 0, first = 0;
  for (size_t i = 0; i < a.volume.raw.size(); ++i)
    if (a.volume.raw[i] != b.volume.raw[i] && diff++ == 0) first = i;
  EXPECT_EQ(diff, 0u) << what << ": " << diff << " voxels differ, first at index " << first;
}

bool has_warning(const Loaded& l, const std::string& part) {
  for (const auto& w : l.info.warnings)
    if (w.find(part) != std::string::npos) return true;
  return false;
}

// The series of the tests: full 16-bit signed range, coronal; 12-bit unsigned CT with a rescale, oblique axial;
// 8-bit MR, sagittal.
std::vector<std::pair<std::string, Series>> sample_series() {
  Series s16;
  s16.row = {1, 0, 0};
  s16.col = {0, 0, -1};
  s16.series_uid = "1.2.826.0.1.3680043.9.9999.101";
  Series u12;
  u12.bits_stored = 12;
  u12.is_signed = false;
  u12.intercept = -1024;
  const double c = std::cos(0.1), sn = std::sin(0.1);
  u12.row = {c, sn, 0};
  u12.col = {-sn, c, 0};
  u12.dz = 2.5;
  u12.series_uid = "1.2.826.0.1.3680043.9.9999.102";
  Series u8;
  u8.nx = 32;  // GDCM's RLE encoder asserts on 8-bit rows of odd length
  u8.ny = 24;
  u8.bits_allocated = u8.bits_stored = 8;
  u8.is_signed = false;
  u8.modality = "MR";
  u8.row = {0, 1, 0};
  u8.col = {0, 0, -1};
  u8.series_uid = "1.2.826.0.1.3680043.9.9999.103";
  return {{"int16", s16}, {"uint12", u12}, {"uint8", u8}};
}

struct Syntax {
  const char* name;
  const char* args;  // gdcmconv options
  const char* uid;   // the syntax they give
};
// The lossless syntaxes gdcmconv writes (JPEG lossless 4.57 is 4.70's stream relabelled: process 14 covers it).
const std::vector<Syntax>& lossless_syntaxes() {
  static const std::vector<Syntax> s = {
      {"implicit VR little endian", "--implicit", "1.2.840.10008.1.2"},
      {"deflated", "--deflated", "1.2.840.10008.1.2.1.99"},
      {"JPEG lossless SV1", "--jpeg", "1.2.840.10008.1.2.4.70"},
      {"JPEG-LS lossless", "--jpegls", "1.2.840.10008.1.2.4.80"},
      {"JPEG 2000 lossless", "--j2k", "1.2.840.10008.1.2.4.90"},
      {"RLE lossless", "--rle", "1.2.840.10008.1.2.5"},
      {"explicit VR big endian", nullptr, "1.2.840.10008.1.2.2"},
  };
  return s;
}

// Converts the series in `dir` into every lossless syntax and checks each load against the original's.
void check_lossless_conversions(const fs::path& dir, const fs::path& work, const std::string& what) {
  const Loaded ref = load1(dir);
  for (const Syntax& s : lossless_syntaxes()) {
    SCOPED_TRACE(what + ", " + s.name);
    const fs::path out = work / (std::string(s.name) + " " + what);
    if (s.args)
      convert_dir(dir, out, s.args);
    else
      to_big_endian(dir, out);
    for (const auto& e : fs::directory_iterator(out)) ASSERT_EQ(syntax_of(e.path()), s.uid) << e.path();
    const Loaded l = load1(out);
    expect_same_volume(ref, l, what + " in " + s.name);
    EXPECT_EQ(l.info.warnings, ref.info.warnings);
    if (std::string(s.uid) == "1.2.840.10008.1.2.4.70") {
      const fs::path relabelled = work / ("JPEG lossless 57 " + what);
      retag_dir(out, relabelled, "1.2.840.10008.1.2.4.57");
      const Loaded r = load1(relabelled);
      expect_same_volume(ref, r, what + " in JPEG lossless 4.57");
      EXPECT_EQ(r.info.warnings, ref.info.warnings);
    }
  }
}

}  // namespace

TEST(DicomSyntaxes, LosslessSyntaxesGiveTheUncompressedVolume) {
  REQUIRE_GDCMCONV();
  const auto work = test::temp_dir("dicom_lossless");
  for (const auto& [name, s] : sample_series()) {
    write_series(work / name, s);
    const Loaded ref = load1(work / name);
    ASSERT_EQ(ref.volume.dims[0] * ref.volume.dims[1] * ref.volume.dims[2], s.nx * s.ny * s.nz);
    check_lossless_conversions(work / name, work, name);
  }
  fs::remove_all(work);
}

// A few real CT slices (LIDC-IDRI-0001: 16-bit signed, rescaled to HU), in every lossless syntax.
TEST(DicomSyntaxes, RealSlicesInEveryLosslessSyntax) {
  REQUIRE_GDCMCONV();
  const std::string data = test::datasets_dir();
  if (data.empty()) GTEST_SKIP() << "no ../shared/datasets";
  const fs::path lidc = fs::path(data) / "lidc-idri-0001-ct-contrast/dicom";
  if (!fs::is_directory(lidc)) GTEST_SKIP() << "no " << lidc;
  const auto work = test::temp_dir("dicom_lidc_syntaxes");
  for (int i = 60; i < 66; ++i) {
    char name[16];
    std::snprintf(name, sizeof name, "%06d.dcm", i);
    fs::create_directories(work / "plain");
    fs::copy_file(lidc / name, work / "plain" / name);
  }
  const Loaded ref = load1(work / "plain");
  ASSERT_EQ(ref.volume.dims[2], 6);
  check_lossless_conversions(work / "plain", work, "LIDC slices");
  fs::remove_all(work);
}

TEST(DicomSyntaxes, LossySyntaxesLoadWithAWarning) {
  REQUIRE_GDCMCONV();
  const auto work = test::temp_dir("dicom_lossy");
  auto series = sample_series();
  struct Case {
    const char* name;
    int series;  // in sample_series()
    const char* args;
    const char* uid;
    const char* label;
  };
  const Case cases[] = {
      {"JPEG baseline", 2, "--jpeg --lossy -q 80", "1.2.840.10008.1.2.4.50",
       "1.2.840.10008.1.2.4.50 (JPEG Baseline (Process 1))"},
      {"JPEG extended", 1, "--jpeg --lossy -q 80", "1.2.840.10008.1.2.4.51",
       "1.2.840.10008.1.2.4.51 (JPEG Extended (Process 2 & 4))"},
      {"JPEG-LS near-lossless", 1, "--jpegls --lossy -e 4", "1.2.840.10008.1.2.4.81",
       "1.2.840.10008.1.2.4.81 (JPEG-LS Lossy (Near-Lossless) Image Compression)"},
      {"JPEG 2000", 1, "--j2k --lossy --irreversible -r 20", "1.2.840.10008.1.2.4.91",
       "1.2.840.10008.1.2.4.91 (JPEG 2000 Image Compression)"},
      {"JPEG 2000 at 8 bits", 2, "--j2k --lossy --irreversible -r 20", "1.2.840.10008.1.2.4.91",
       "1.2.840.10008.1.2.4.91 (JPEG 2000 Image Compression)"},
  };
  for (auto& [name, s] : series) {
    s.noisy = false;  // smooth images, which lossy codecs keep close
    write_series(work / name, s);
  }
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const auto& [sname, s] = series[size_t(c.series)];
    const fs::path out = work / c.name;
    convert_dir(work / sname, out, c.args);
    for (const auto& e : fs::directory_iterator(out)) ASSERT_EQ(syntax_of(e.path()), c.uid) << e.path();
    const Loaded ref = load1(work / sname), l = load1(out);
    expect_same_volume(ref, l, c.name, false);
    std::vector<std::string> expected = {"5 of 5 files hold lossy compressed pixel data, transfer syntax " +
                                         std::string(c.label) + ": values may differ from the acquired images"};
    expected.insert(expected.end(), ref.info.warnings.begin(), ref.info.warnings.end());
    EXPECT_EQ(l.info.warnings, expected);
    // Close to the original, not equal.
    double err = 0;
    size_t differ = 0;
    for (size_t i = 0; i < l.volume.raw.size(); ++i) {
      err += std::abs(int(l.volume.raw[i]) - int(ref.volume.raw[i]));
      differ += l.volume.raw[i] != ref.volume.raw[i];
    }
    const double range = (1 << s.bits_stored) - 1;
    EXPECT_GT(differ, 0u);
    EXPECT_LT(err / double(l.volume.raw.size()), 0.03 * range);
  }
  // Lossy JPEG 2000 without its Lossy Image Compression flag: GDCM finds the irreversible wavelet in the stream.
  {
    const fs::path out = work / "JPEG 2000 unflagged";
    fs::create_directories(out);
    for (const auto& e : fs::directory_iterator(work / "JPEG 2000")) {
      gdcm::Reader r;
      r.SetFileName(e.path().c_str());
      ASSERT_TRUE(r.Read());
      gdcm::DataSet& ds = r.GetFile().GetDataSet();
      ASSERT_TRUE(ds.FindDataElement(gdcm::Tag(0x0028, 0x2110)));
      ds.Remove(gdcm::Tag(0x0028, 0x2110));
      ds.Remove(gdcm::Tag(0x0028, 0x2112));
      ds.Remove(gdcm::Tag(0x0028, 0x2114));
      gdcm::Writer w;
      w.SetFileName((out / e.path().filename()).c_str());
      w.SetFile(r.GetFile());
      ASSERT_TRUE(w.Write());
    }
    EXPECT_TRUE(has_warning(load1(out),
                            "5 of 5 files hold lossy compressed pixel data, transfer syntax 1.2.840.10008.1.2.4.91"));
  }
  // Lossy data decompressed into a native syntax keep their flag, and the warning.
  {
    const fs::path out = work / "decompressed";
    convert_dir(work / "JPEG extended", out, "--raw");
    for (const auto& e : fs::directory_iterator(out)) ASSERT_EQ(syntax_of(e.path()), "1.2.840.10008.1.2.1");
    const Loaded l = load1(out);
    expect_same_volume(load1(work / "JPEG extended"), l, "decompressed lossy");
    EXPECT_TRUE(has_warning(l, "5 of 5 files hold pixel data that were lossy compressed (Lossy Image Compression 01)"));
  }
  // JPEG-LS with NEAR = 0 is lossless in the near-lossless syntax: no warning.
  {
    const fs::path out = work / "JPEG-LS near 0";
    convert_dir(work / "uint12", out, "--jpegls");
    retag_dir(out, work / "JPEG-LS near 0 as 81", "1.2.840.10008.1.2.4.81");
    const Loaded l = load1(work / "JPEG-LS near 0 as 81");
    const Loaded ref = load1(work / "uint12");
    expect_same_volume(ref, l, "JPEG-LS NEAR 0");
    EXPECT_EQ(l.info.warnings, ref.info.warnings);
  }
  fs::remove_all(work);
}

TEST(DicomSyntaxes, UnsupportedSyntaxIsAnErrorNamingIt) {
  REQUIRE_GDCMCONV();
  const auto work = test::temp_dir("dicom_unsupported");
  Series s = sample_series()[0].second;
  write_series(work / "plain", s);
  convert_dir(work / "plain", work / "jpeg", "--jpeg");
  const std::pair<const char*, const char*> syntaxes[] = {
      {"1.2.840.10008.1.2.4.100", "1.2.840.10008.1.2.4.100 (MPEG2 Main Profile @ Main Level)"},
      {"1.2.840.10008.1.2.4.92",
       "1.2.840.10008.1.2.4.92 (JPEG 2000 Part 2 Multi-component Image Compression (Lossless Only))"},
      {"1.2.840.10008.1.2.4.201", "1.2.840.10008.1.2.4.201 (unknown)"},  // HTJ2K, newer than this GDCM
      {"1.2.826.0.1.3680043.9.9999.7", "1.2.826.0.1.3680043.9.9999.7 (unknown)"},
  };
  for (const auto& [uid, label] : syntaxes) {
    SCOPED_TRACE(uid);
    const fs::path dir = work / uid;
    retag_dir(work / "jpeg", dir, uid);
    const std::string first = (dir / "s1.dcm").string();
    const std::string expected = first + ": transfer syntax " + label +
                                 " is not supported (mipcast reads native, deflated, JPEG, JPEG-LS, JPEG 2000 and RLE "
                                 "DICOM)";
    try {
      load1(dir);
      ADD_FAILURE() << "loaded";
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()), expected);
    }
    try {
      load1(first);
      ADD_FAILURE() << "loaded";
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()), expected);
    }
    // The command: one line, exit 1, no output.
    const auto r = test::run("render '" + dir.string() + "' -o '" + (work / "x.png").string() + "'", work);
    EXPECT_EQ(r.status, 1);
    EXPECT_EQ(r.err, "mipcast: error: " + expected + "\n");
    EXPECT_FALSE(fs::exists(work / "x.png"));
  }
  // Beside a series mipcast reads, files of another series in such a syntax are left out, with a warning.
  {
    const fs::path dir = work / "mixed";
    fs::create_directories(dir);
    for (const auto& e : fs::directory_iterator(work / "jpeg")) fs::copy_file(e.path(), dir / e.path().filename());
    Series other = s;
    other.nz = 3;
    other.series_uid = "1.2.826.0.1.3680043.9.9999.109";
    write_series(work / "other", other);
    for (const auto& e : fs::directory_iterator(work / "other"))
      retag(e.path(), dir / ("o" + e.path().filename().string()), "1.2.840.10008.1.2.4.100");
    const Loaded l = load1(dir);
    expect_same_volume(load1(work / "plain"), l, "mixed directory");
    EXPECT_TRUE(has_warning(l, "3 files of other series left out: transfer syntax 1.2.840.10008.1.2.4.100"));
    LoadOptions opt;
    opt.series_uid = other.series_uid;
    EXPECT_THROW(load_volume({dir.string()}, opt), Error);
  }
  fs::remove_all(work);
}

TEST(DicomMultiframe, EnhancedCtAndMrLoadLikeTheirSeries) {
  REQUIRE_GDCMCONV();
  const auto work = test::temp_dir("dicom_multiframe");
  auto series = sample_series();
  series[2].second.slope = 2;  // MR with a rescale
  series[2].second.intercept = 5;
  for (const auto& [name, s] : series) {
    SCOPED_TRACE(name);
    write_series(work / name, s);
    const Loaded ref = load1(work / name);
    std::vector<int> ascending(size_t(s.nz)), descending, shuffled = {3, 0, 4, 1, 2};
    std::iota(ascending.begin(), ascending.end(), 0);
    descending.assign(ascending.rbegin(), ascending.rend());
    for (const auto& [order_name, order] :
         {std::pair{"ascending", ascending}, std::pair{"descending", descending}, std::pair{"shuffled", shuffled}}) {
      const fs::path file = work / (name + "_" + order_name + ".dcm");
      write_multiframe(file, s, order);
      const Loaded l = load1(file);
      expect_same_volume(ref, l, name + " enhanced, frames " + order_name);
      EXPECT_EQ(l.info.warnings, ref.info.warnings);
      // The same file alone in a directory.
      const fs::path dir = work / (name + "_" + order_name);
      fs::create_directories(dir);
      fs::copy_file(file, dir / "frames.dcm");
      const Loaded d = load1(dir);
      expect_same_volume(ref, d, name + " enhanced in a directory, frames " + order_name);
      EXPECT_EQ(d.info.series_uid, s.series_uid);
      // Compressed multi-frame objects.
      if (std::string(order_name) != "shuffled") continue;
      for (const Syntax& syn : lossless_syntaxes()) {
        if (!syn.args) continue;
        const fs::path c = work / (name + " " + syn.name + ".dcm");
        const std::string cmd = gdcmconv() + " --quiet " + syn.args + " '" + file.string() + "' '" + c.string() + "'";
        ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
        ASSERT_EQ(syntax_of(c), syn.uid);
        expect_same_volume(ref, load1(c), name + " enhanced in " + syn.name);
      }
    }
  }
  fs::remove_all(work);
}

TEST(DicomMultiframe, FramesThatDoNotFormOneStackAreRefused) {
  const auto work = test::temp_dir("dicom_multiframe_bad");
  const Series s = sample_series()[0].second;
  const std::vector<int> order = {0, 1, 2, 3, 4};
  const std::pair<Spoil, std::string> cases[] = {
      {Spoil::SamePosition,
       ": 5 frames at only 4 positions (several phases, echoes or stacks in one object) are not "
       "supported"},
      {Spoil::Orientation,
       ": frame 3 has another orientation than frame 1: frames of several orientations are not "
       "supported"},
      {Spoil::Rescale, ": frame 3 has another rescale slope or intercept than frame 1: not supported"},
      {Spoil::MissingFrameGroup, ": malformed DICOM: 4 per-frame functional groups for 5 frames"},
  };
  for (const auto& [spoil, message] : cases) {
    SCOPED_TRACE(message);
    const fs::path file = work / ("bad" + std::to_string(int(spoil)) + ".dcm");
    write_multiframe(file, s, order, spoil);
    try {
      load1(file);
      ADD_FAILURE() << "loaded";
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()), file.string() + message);
    }
  }
  fs::remove_all(work);
}

// ---- mipcast's own reader of native series (src/io/dicom_native.cpp) against the GDCM path it stands in for ----

namespace {

// The GDCM path (in this process), as load_volume took it for every series before the native reader.
Loaded load_through_gdcm(const fs::path& dir, const LoadOptions& opt = {}) {
  return read_dicom_dir(dir.string(), check_dicom_dir(dir.string()), opt);
}
bool read_natively(const fs::path& dir, const LoadOptions& opt = {}) {
  return read_native_dicom_dir(dir.string(), check_dicom_dir(dir.string()), opt).has_value();
}

// Everything load_volume gives, bit for bit.
void expect_identical(const Loaded& a, const Loaded& b, const std::string& what) {
  expect_same_volume(a, b, what);
  EXPECT_EQ(a.info.stored_type, b.info.stored_type) << what;
  EXPECT_EQ(a.info.spacing_as_read, b.info.spacing_as_read) << what;
  EXPECT_EQ(a.info.direction, b.info.direction) << what;
  EXPECT_EQ(a.info.obliquity_deg, b.info.obliquity_deg) << what;
  EXPECT_EQ(a.info.series_uid, b.info.series_uid) << what;
  EXPECT_EQ(a.info.series_count, b.info.series_count) << what;
  EXPECT_EQ(a.info.format, b.info.format) << what;
  EXPECT_EQ(a.info.warnings, b.info.warnings) << what;
  EXPECT_EQ(a.place.whole_dims, b.place.whole_dims) << what;
  EXPECT_EQ(a.place.origin, b.place.origin) << what;
}

void expect_native_like_gdcm(const fs::path& dir, const std::string& what, const LoadOptions& opt = {}) {
  SCOPED_TRACE(what);
  EXPECT_TRUE(read_natively(dir, opt)) << what << ": not read by the native reader";
  expect_identical(load_through_gdcm(dir, opt), load_volume({dir.string()}, opt), what);
}

}  // namespace

TEST(DicomNative, SeriesLoadAsThroughGdcm) {
  const auto work = test::temp_dir("dicom_native");
  auto series = sample_series();
  Series s16 = series[0].second, u8 = series[2].second;
  // The stored types and rescales that give each of GDCM's output types: none (int16, uint8), an integer
  // rescale within 16 bits (MR uint8 * 2 + 5), one beyond (uint16 - 1024: int32, mapped linearly), and a
  // fractional one (float64).
  Series mr = u8;
  mr.slope = 2, mr.intercept = 5;
  mr.series_uid += ".1";
  Series u16 = s16;
  u16.is_signed = false;
  u16.intercept = -1024;
  u16.series_uid += ".2";
  Series frac = s16;
  frac.slope = 0.25, frac.intercept = -3.5;
  frac.noisy = false;
  frac.series_uid += ".3";
  // 12 of 16 bits stored (rescaled, and not), some pixels with the unused bits set: GDCM clears them or extends
  // the sign into them.
  Series u12 = series[1].second;
  u12.unused_bits_set = true;
  Series s12 = u12;
  s12.is_signed = true;
  s12.intercept = 0;
  s12.series_uid += ".5";
  Series oblique = s16;  // a tilt of the slice plane: the snapping warning, and rows and columns made orthogonal
  const double c = std::cos(0.2), sn = std::sin(0.2);
  oblique.row = {c, 0, sn};
  oblique.col = {0, 1, 0};
  oblique.series_uid += ".4";
  for (const auto& [name, s] :
       {std::pair{"int16 coronal", s16}, std::pair{"uint8 MR sagittal", u8}, std::pair{"MR rescaled", mr},
        std::pair{"uint16 - 1024", u16}, std::pair{"fractional rescale", frac}, std::pair{"oblique", oblique},
        std::pair{"uint12 - 1024", u12}, std::pair{"int12", s12}}) {
    write_series(work / name, s);
    expect_native_like_gdcm(work / name, name);
  }
  // Uneven gaps and a gantry tilt: the series' warnings.
  {
    const fs::path dir = work / "uneven";
    write_series(dir, s16);
    fs::remove(dir / "s2.dcm");
    expect_native_like_gdcm(dir, "a slice missing");
  }
  // Two series: the larger one, or the one asked for; an unknown one is the same error.
  {
    const fs::path dir = work / "two";
    write_series(dir, s16);
    Series other = s16;
    other.nz = 3;
    other.series_uid = "1.2.826.0.1.3680043.9.9999.119";
    write_series(work / "other", other);
    for (const auto& e : fs::directory_iterator(work / "other"))
      fs::copy_file(e.path(), dir / ("o" + e.path().filename().string()));
    expect_native_like_gdcm(dir, "two series");
    LoadOptions opt;
    opt.series_uid = other.series_uid;
    expect_native_like_gdcm(dir, "two series, the smaller asked for", opt);
    opt.series_uid = "1.2.3";
    std::string gdcm_error, native_error;
    try {
      load_through_gdcm(dir, opt);
    } catch (const Error& e) {
      gdcm_error = e.what();
    }
    try {
      load_volume({dir.string()}, opt);
    } catch (const Error& e) {
      native_error = e.what();
    }
    EXPECT_FALSE(native_error.empty());
    EXPECT_EQ(native_error, gdcm_error);
  }
  // Parts of the series (bricking layer by layer), as the GDCM path reads them.
  for (const auto& [first, last] : {std::pair{0, 1}, std::pair{1, 3}, std::pair{3, 4}}) {
    LoadOptions opt;
    opt.part = [first, last](const std::array<int64_t, 3>&, int) { return std::array<int64_t, 2>{first, last}; };
    expect_native_like_gdcm(work / "int16 coronal", "part " + std::to_string(first) + ".." + std::to_string(last), opt);
    expect_native_like_gdcm(work / "uint8 MR sagittal", "MR part", opt);
  }
  fs::remove_all(work);
}

// What the native reader leaves to GDCM: the directory is read as before.
TEST(DicomNative, OtherSeriesGoThroughGdcm) {
  const auto work = test::temp_dir("dicom_native_other");
  const auto series = sample_series();
  // Two slices at one position: the order of the stack is GDCM's.
  Series s16 = series[0].second;
  write_series(work / "dup", s16);
  fs::copy_file(work / "dup" / "s1.dcm", work / "dup" / "s1copy.dcm");
  EXPECT_FALSE(read_natively(work / "dup"));
  expect_identical(load_through_gdcm(work / "dup"), load_volume({(work / "dup").string()}, {}), "duplicate");
  fs::remove_all(work);
}

// The real CT series, whole and in parts.
TEST(DicomNative, RealSeriesLoadsAsThroughGdcm) {
  const std::string data = test::datasets_dir();
  if (data.empty()) GTEST_SKIP() << "no ../shared/datasets";
  const fs::path lidc = fs::path(data) / "lidc-idri-0001-ct-contrast/dicom";
  if (!fs::is_directory(lidc)) GTEST_SKIP() << "no " << lidc;
  expect_native_like_gdcm(lidc, "LIDC-IDRI-0001");
  LoadOptions opt;
  opt.part = [](const std::array<int64_t, 3>&, int) { return std::array<int64_t, 2>{40, 87}; };
  expect_native_like_gdcm(lidc, "LIDC-IDRI-0001 part", opt);
}

// The native reader's rescale (src/io/dicom_native.cpp, without GDCM) against gdcm::Rescaler: the type for every
// pixel format and rescale it takes, and the values over the whole stored range.
TEST(DicomNative, RescaleAsGdcm) {
  const double intercepts[] = {0, -1024, 1024, -32768, 32767, 65535, -1000, 0.5, -1000.5, 1e6, -1e6, 2147483647.0};
  const double slopes[] = {1, 2, 3, -1, -2, 1000, 65536, 0.5, 1e-3, 2.5};
  int compared = 0, integers = 0;
  for (const uint64_t allocated : {8, 16})
    for (uint64_t stored = 2; stored <= allocated; ++stored)
      for (const bool is_signed : {false, true})
        for (const double intercept : intercepts)
          for (const double slope : slopes) {
            const auto ours = rescaled_component(allocated, stored, is_signed, intercept, slope);
            if (ours == itk::IOComponentEnum::UNKNOWNCOMPONENTTYPE) continue;
            gdcm::Rescaler r;
            r.SetIntercept(intercept);
            r.SetSlope(slope);
            r.SetPixelFormat(
                gdcm::PixelFormat(1, uint16_t(allocated), uint16_t(stored), uint16_t(stored - 1), uint16_t(is_signed)));
            const char* expected = "?";
            switch (r.ComputeInterceptSlopePixelType()) {
              case gdcm::PixelFormat::UINT8:
                expected = "unsigned_char";
                break;
              case gdcm::PixelFormat::INT8:
                expected = "char";
                break;
              case gdcm::PixelFormat::UINT16:
                expected = "unsigned_short";
                break;
              case gdcm::PixelFormat::INT16:
                expected = "short";
                break;
              case gdcm::PixelFormat::UINT32:
                expected = "unsigned_int";
                break;
              case gdcm::PixelFormat::INT32:
                expected = "int";
                break;
              case gdcm::PixelFormat::FLOAT32:
                expected = "float";
                break;
              case gdcm::PixelFormat::FLOAT64:
                expected = "double";
                break;
              default:
                break;
            }
            const std::string what = std::to_string(allocated) + "/" + std::to_string(stored) +
                                     (is_signed ? " signed" : " unsigned") + ", intercept " +
                                     std::to_string(intercept) + ", slope " + std::to_string(slope);
            ASSERT_EQ(itk::ImageIOBase::GetComponentTypeAsString(ours), expected) << what;
            ++compared;
            integers += ours != itk::IOComponentEnum::DOUBLE;
            // Every stored value, rescaled by both.
            const size_t count = size_t(1) << stored, bytes = count * allocated / 8;
            std::vector<char> raw(bytes);
            for (size_t i = 0; i < count; ++i) {
              const int64_t v = is_signed ? int64_t(i) - int64_t(count / 2) : int64_t(i);
              if (allocated == 16)
                reinterpret_cast<int16_t*>(raw.data())[i] = int16_t(v);
              else
                raw[i] = char(int8_t(v));
            }
            with_component_type(ours, what, [&](auto tag) {
              using T = decltype(tag);
              // Unrescaled values GDCM copies as stored, whatever their type (the native reader leaves those to it).
              if (slope == 1 && intercept == 0 && sizeof(T) * 8 != allocated) return;
              std::vector<T> a(count), b(count);
              rescale_stored(raw.data(), allocated, is_signed, count, intercept, slope, a.data());
              r.Rescale(reinterpret_cast<char*>(b.data()), raw.data(), bytes);
              ASSERT_EQ(0, std::memcmp(a.data(), b.data(), count * sizeof(T))) << what;
            });
          }
  // The common CT and MR rescales are among those the native reader takes.
  EXPECT_NE(rescaled_component(16, 12, false, -1024, 1), itk::IOComponentEnum::UNKNOWNCOMPONENTTYPE);
  EXPECT_NE(rescaled_component(16, 16, true, 0, 1), itk::IOComponentEnum::UNKNOWNCOMPONENTTYPE);
  EXPECT_NE(rescaled_component(16, 12, false, 0, 2.5), itk::IOComponentEnum::UNKNOWNCOMPONENTTYPE);
  EXPECT_GT(integers, 500);
  EXPECT_GT(compared, integers);
}
