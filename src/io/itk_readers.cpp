// DICOM series, NIfTI, NRRD and MetaImage through ITK's image IO modules.
#include <gdcmTrace.h>
#include <itkGDCMImageIO.h>
#include <itkGDCMSeriesFileNames.h>
#include <itkMetaDataObject.h>
#include <itkMetaImageIO.h>
#include <itkNiftiImageIO.h>
#include <itkNrrdImageIO.h>
#include <itkObject.h>
#include <malloc.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <numeric>
#include <regex>
#include <sstream>

#include "isolate.hpp"
#include "itk_module.hpp"
#include "itk_types.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/threads.hpp"
#include "readers.hpp"

namespace fs = std::filesystem;

namespace mipcast {

namespace {

using IOComponent = itk::IOComponentEnum;

/// ITK's multi-line exception text reduced to one line.
std::string one_line(const itk::ExceptionObject& e) {
  std::string s = e.GetDescription();
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  static const std::regex object(R"((itk::ERROR|ITK ERROR): \w+\(0x[0-9a-f]+\): )");  // the reporting object's address
  s = std::regex_replace(s, object, "");
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

size_t component_bytes(IOComponent c) {
  switch (c) {
    case IOComponent::UCHAR:
    case IOComponent::CHAR:
      return 1;
    case IOComponent::USHORT:
    case IOComponent::SHORT:
      return 2;
    case IOComponent::UINT:
    case IOComponent::INT:
    case IOComponent::FLOAT:
      return 4;
    case IOComponent::ULONG:
    case IOComponent::LONG:
    case IOComponent::ULONGLONG:
    case IOComponent::LONGLONG:
    case IOComponent::DOUBLE:
      return 8;
    default:
      return 0;
  }
}

/// Some ITK IO modules (MetaIO) report a short read on std::cerr instead of failing: capture what they print
/// while reading and turn any message into an error.
class CerrCapture {
 public:
  CerrCapture() : old_(std::cerr.rdbuf(buf_.rdbuf())) {}
  ~CerrCapture() { std::cerr.rdbuf(old_); }
  std::string first_line() const {
    std::string s = buf_.str();
    const size_t start = s.find_first_not_of(" \n\t");
    if (start == std::string::npos) return "";
    s = s.substr(start);
    return s.substr(0, s.find('\n'));
  }

 private:
  std::ostringstream buf_;
  std::streambuf* old_;
};

/// Reads the whole image of `io` (header already read) into dst.
void read_whole(itk::ImageIOBase* io, void* dst) {
  itk::ImageIORegion region(io->GetNumberOfDimensions());
  for (unsigned a = 0; a < io->GetNumberOfDimensions(); ++a) region.SetSize(a, io->GetDimensions(a));
  io->SetIORegion(region);
  io->Read(dst);
}

/// Where the voxels of an uncompressed NIfTI, MetaImage or NRRD file are: the file holding them and the byte they
/// start at. Unknown (compressed, data at the end, lists of files): no file. ITK's readers fill what a short file
/// lacks with zeros or stale bytes without a word, so the reader checks the extent against this first.
struct DataExtent {
  std::string file;
  uint64_t offset = 0;
  uint64_t voxel_bytes = 0;  // as stored (NIfTI's bitpix; ITK's type may be the rescaled one); 0: ITK's type
  // Whether the voxels ITK gives are the stored ones, one slice after the other from `offset` (no rescale, no skip
  // whose meaning varies), so that the parent may read them itself; for NIfTI-1, also the stored type (ITK's
  // component type it gives without a rescale); for NIfTI-1 and MetaImage the byte order.
  bool plain = false;
  IOComponent nifti_type = IOComponent::UNKNOWNCOMPONENTTYPE;
  bool big_endian = false;
  // Compressed voxels: "gzip" (a .nii.gz, NRRD gzip), "zlib" (MetaImage), "bzip2" (NRRD, which ITK does not read),
  // their stream starting at byte `stream_start` of `file`; `offset` is then in the decompressed stream.
  std::string compression;
  uint64_t stream_start = 0;
  // The first spacing field of the header that is not a spacing (zero, negative, not finite), as "FIELD is VALUE";
  // ITK's readers replace some of them by 1 mm without a word.
  std::string bad_spacing;
  HeaderFields header;  // NRRD and MetaImage: the header, up to the data
};

/// "FIELD is VALUE" when `v` is not a spacing in mm, else "".
std::string bad_spacing_value(const std::string& field, double v) {
  if (v > 0 && std::isfinite(v)) return "";
  std::ostringstream o;
  o << field << " is " << v;
  return o.str();
}

/// The numbers of a header value: "1 1.5 nan" or "(1,0,0) (0,1,0)". Words that are no number ("none") are skipped.
std::vector<double> header_numbers(const std::string& value) {
  std::vector<double> out;
  std::string t = value;
  for (char& c : t)
    if (c == '(' || c == ')' || c == ',') c = ' ';
  std::istringstream in(t);
  std::string w;
  while (in >> w) {
    char* end = nullptr;
    const double v = std::strtod(w.c_str(), &end);
    if (end != w.c_str() && *end == 0) out.push_back(v);
  }
  return out;
}

DataExtent data_extent(const std::string& path, const std::string& format) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return {};
  const auto beside = [&](const std::string& name) { return (fs::path(path).parent_path() / name).string(); };
  if (format == "NIfTI") {
    const bool gz = path.size() >= 7 && path.compare(path.size() - 7, 7, ".nii.gz") == 0;
    if (!gz && (path.size() < 4 || path.compare(path.size() - 4, 4, ".nii") != 0)) return {};
    char h[176] = {};
    if (gz) {
      gzFile z = gzopen(path.c_str(), "rb");
      if (!z) return {};
      const int n = gzread(z, h, sizeof h);
      gzclose(z);
      if (n != int(sizeof h)) return {};
    } else {
      f.read(h, sizeof h);
    }
    int32_t n;
    std::memcpy(&n, h, 4);
    const bool swap = n != 348 && n != 540;
    if (swap) n = int32_t(__builtin_bswap32(uint32_t(n)));
    uint16_t bitpix;
    std::memcpy(&bitpix, h + (n == 348 ? 72 : 14), 2);
    if (swap) bitpix = __builtin_bswap16(bitpix);
    // pixdim[1..3]: the voxel spacing (NIfTI-1: floats from byte 76, NIfTI-2: doubles from byte 104).
    std::string bad;
    for (int a = 1; a <= 3 && bad.empty(); ++a) {
      double v;
      if (n == 348) {
        uint32_t bits;
        std::memcpy(&bits, h + 76 + 4 * a, 4);
        if (swap) bits = __builtin_bswap32(bits);
        float f;
        std::memcpy(&f, &bits, 4);
        v = f;
      } else {
        uint64_t bits;
        std::memcpy(&bits, h + 104 + 8 * a, 8);
        if (swap) bits = __builtin_bswap64(bits);
        std::memcpy(&v, &bits, 8);
      }
      bad = bad_spacing_value("pixdim[" + std::to_string(a) + "]", v);
    }
    if (bitpix % 8 != 0 || bitpix == 0) {
      DataExtent d;
      d.bad_spacing = bad;
      return d;
    }
    if (n == 348) {
      const auto f32 = [&](int at) {
        uint32_t bits;
        std::memcpy(&bits, h + at, 4);
        if (swap) bits = __builtin_bswap32(bits);
        float v;
        std::memcpy(&v, &bits, 4);
        return v;
      };
      const float vox = f32(108), slope = f32(112), inter = f32(116);
      DataExtent d;
      d.file = path;
      d.offset = uint64_t(std::max(352.0f, std::isfinite(vox) ? vox : 0.0f));
      d.voxel_bytes = bitpix / 8u;
      int16_t datatype;
      std::memcpy(&datatype, h + 70, 2);
      if (swap) datatype = int16_t(__builtin_bswap16(uint16_t(datatype)));
      static const std::map<int, IOComponent> types = {
          {2, IOComponent::UCHAR},   {4, IOComponent::SHORT},  {8, IOComponent::INT},      {16, IOComponent::FLOAT},
          {64, IOComponent::DOUBLE}, {256, IOComponent::CHAR}, {512, IOComponent::USHORT}, {768, IOComponent::UINT}};
      if (const auto t = types.find(datatype); t != types.end()) d.nifti_type = t->second;
      d.plain = vox >= 352 && vox == std::floor(vox) && (slope == 0 || slope == 1) && inter == 0;
      d.big_endian = swap;  // mipcast runs on little-endian machines

      if (gz) d.compression = "gzip";
      d.bad_spacing = bad;
      return d;
    }
    DataExtent d;
    d.bad_spacing = bad;
    if (n == 540) {
      uint64_t vox;
      std::memcpy(&vox, h + 168, 8);
      d.file = path;
      d.offset = swap ? __builtin_bswap64(vox) : vox;
      d.voxel_bytes = bitpix / 8u;
      if (gz) d.compression = "gzip";
    }
    return d;
  }
  // MetaImage and NRRD: "key = value" or "key: value" lines up to the data (or a blank line, for NRRD).
  std::string data, compression, bad;
  int64_t skip = 0;
  bool raw = format == "MetaImage", line_skip = false;
  int msb = -1;  // MetaImage: the byte order its two keys give (-2: they disagree)
  const auto check_spacing = [&](const std::string& key, const std::string& value, bool vectors) {
    if (!bad.empty() || value == "none") return;
    const std::vector<double> v = header_numbers(value);
    if (vectors) {  // NRRD space directions: one vector per axis, its length the spacing ("none" for no axis)
      std::istringstream in(value);
      std::string w;
      int axis = 0;
      while (in >> w && bad.empty()) {
        if (w == "none") continue;
        const std::vector<double> c = header_numbers(w);
        double len = 0;
        bool finite = true;
        for (double x : c) len += x * x, finite = finite && std::isfinite(x);
        if (!finite || !(len > 0))
          bad = key + " of axis " + std::to_string(axis) + " is " + w + (finite ? " (zero length)" : "");
        ++axis;
      }
      return;
    }
    for (size_t a = 0; a < std::min<size_t>(v.size(), 3) && bad.empty(); ++a)
      bad = bad_spacing_value(key + " (axis " + std::to_string(a) + ")", v[a]);
  };
  const HeaderFields h = read_header(path, format == "NRRD");
  for (const auto& [key, value] : h.fields) {
    if (format == "NRRD") {
      if (key == "encoding") {
        raw = value == "raw";
        if (value == "gzip" || value == "gz") compression = "gzip";
        if (value == "bzip2" || value == "bz2") compression = "bzip2";
      }
      if (key == "data file" || key == "datafile") data = value;
      if (key == "byte skip" || key == "byteskip") skip = std::atoll(value.c_str());
      if (key == "line skip" || key == "lineskip") line_skip = true;
      if (key == "spacings") check_spacing(key, value, false);
      if (key == "space directions") check_spacing(key, value, true);
    } else {
      if (key == "CompressedData") {
        raw = value != "True" && value != "true";
        if (!raw) compression = "zlib";
      }
      if (key == "ElementSpacing") check_spacing(key, value, false);
      if (key == "HeaderSize") skip = std::atoll(value.c_str());
      if (key == "BinaryDataByteOrderMSB" || key == "ElementByteOrderMSB") {
        const int m = value == "True" || value == "true" ? 1 : 0;
        msb = msb == -1 || msb == m ? m : -2;
      }
      if (key == "ElementDataFile") data = value;
    }
  }
  DataExtent none;
  none.bad_spacing = bad;
  none.header = h;
  if (compression == "bzip2") {
    none.compression = compression;
    return none;
  }
  if ((!raw && compression.empty()) || skip < 0 || line_skip || data.find_first_of("% ") != std::string::npos ||
      data == "LIST")
    return none;
  DataExtent d = none;
  if (data.empty() || data == "LOCAL") {
    if ((format == "MetaImage" && data.empty()) || !h.complete) return none;
    d.file = path;
    d.offset = h.end + uint64_t(skip);
  } else {
    d.file = beside(data);
    d.offset = uint64_t(skip);
  }
  d.plain = skip == 0 && msb != -2;
  d.big_endian = msb == 1;
  if (!compression.empty()) {  // MetaImage's HeaderSize and NRRD's byte skip count decompressed bytes
    d.compression = compression;
    d.stream_start = d.file == path ? d.offset - uint64_t(skip) : 0;
    d.offset = uint64_t(skip);
  }
  return d;
}

/// "" when the columns of `dir` (one per file axis) are directions of a volume: finite, of non-zero length and not
/// parallel (sheared is valid: its obliquity is reported). Else what is wrong, naming the axes.
std::string degenerate_direction(const std::array<std::array<double, 3>, 3>& dir) {
  std::array<std::array<double, 3>, 3> unit{};
  for (int a = 0; a < 3; ++a) {
    double len = 0;
    bool finite = true;
    for (int r = 0; r < 3; ++r) len += dir[r][a] * dir[r][a], finite = finite && std::isfinite(dir[r][a]);
    if (!finite || !(len > 1e-12)) {
      std::ostringstream o;
      o << "the direction of axis " << a << " (" << dir[0][a] << ", " << dir[1][a] << ", " << dir[2][a] << ") is "
        << (finite ? "of zero length" : "not finite");
      return o.str();
    }
    for (int r = 0; r < 3; ++r) unit[a][r] = dir[r][a] / std::sqrt(len);
  }
  for (int i = 0; i < 3; ++i)
    for (int j = i + 1; j < 3; ++j) {
      const auto& u = unit[size_t(i)];
      const auto& v = unit[size_t(j)];
      const std::array<double, 3> c{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
      if (std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) < 1e-3)
        return "the directions of axes " + std::to_string(i) + " and " + std::to_string(j) + " are parallel";
    }
  return "";
}

/// A detached copy of the NRRD or MetaImage header of `path` whose spacing fields read 1 and whose data are those of
/// `path`, in the temporary directory, for a file whose own spacing is replaced by the given one (ITK's readers refuse
/// some of the spacings they would replace). Returns its path.
std::string patched_header(const std::string& path, const std::string& format, const DataExtent& d) {
  const bool nrrd = format == "NRRD";
  static std::atomic<int> count{0};
  const fs::path out = fs::temp_directory_path() / ("mipcast-" + std::to_string(::getpid()) + "-" +
                                                    std::to_string(count++) + (nrrd ? ".nhdr" : ".mhd"));
  const auto ones = [](const std::string& value, bool vectors) {
    std::istringstream in(value);
    std::string w, r;
    int axis = 0;
    while (in >> w) {
      if (!r.empty()) r += ' ';
      if (w == "none") {
        r += w;
        continue;
      }
      r += vectors ? std::string(axis == 0 ? "(1,0,0)" : axis == 1 ? "(0,1,0)" : "(0,0,1)") : "1";
      ++axis;
    }
    return r;
  };
  const std::string abs = fs::absolute(path).string();
  std::ostringstream h;
  bool detached = false;
  for (size_t i = 0; i < d.header.lines.size(); ++i) {
    const auto& [key, value] = d.header.fields[i];
    const std::string sep = nrrd ? ": " : " = ";
    if (key == "spacings" || key == "ElementSpacing" || key == "ElementSize") {
      h << key << sep << ones(value, false) << "\n";
    } else if (key == "space directions") {
      h << key << sep << ones(value, true) << "\n";
    } else if (key == "data file" || key == "datafile" || key == "ElementDataFile") {
      detached = value != "LOCAL";
      if (!detached && !nrrd)  // the data after this header: ElementDataFile is its last line
        h << "HeaderSize = " << (d.compression.empty() ? d.offset : d.stream_start) << "\n";
      h << key << sep << (detached ? fs::absolute(fs::path(path).parent_path() / value).string() : abs) << "\n";
    } else {
      h << d.header.lines[i] << "\n";
    }
  }
  // An attached NRRD's data follow its lines and the blank one.
  if (nrrd && !detached) h << "data file: " << abs << "\nline skip: " << d.header.lines.size() + 1 << "\n";
  std::ofstream(out, std::ios::binary) << h.str();
  return out.string();
}

/// The raw type (read_voxel_plan) of an ITK component type stored in that byte order; "" for none.
std::string raw_type_name(IOComponent c, bool big_endian) {
  const char* end = big_endian ? "be" : "le";
  switch (c) {
    case IOComponent::UCHAR:
      return "u8";
    case IOComponent::CHAR:
      return "i8";
    case IOComponent::USHORT:
      return std::string("u16") + end;
    case IOComponent::SHORT:
      return std::string("i16") + end;
    case IOComponent::UINT:
      return std::string("u32") + end;
    case IOComponent::INT:
      return std::string("i32") + end;
    case IOComponent::FLOAT:
      return std::string("f32") + end;
    case IOComponent::DOUBLE:
      return std::string("f64") + end;
    default:
      return "";
  }
}

/// " (transfer syntax UID (name))", for errors of DICOM files; "" without a syntax.
std::string in_syntax(const std::string& uid) {
  return uid.empty() ? "" : " (transfer syntax " + gdcm_syntax_label(uid) + ")";
}

void quiet_itk() {
  static const bool once = [] {
    itk::Object::GlobalWarningDisplayOff();
    gdcm::Trace::WarningOff();  // GDCM's own notes on odd files go to stderr otherwise
    return true;
  }();
  (void)once;
}

}  // namespace

Loaded itk_read_file(const std::string& path, const std::string& format, const LoadOptions& opt, VoxelPlan* plan) {
  quiet_itk();
  itk::ImageIOBase::Pointer io;
  const bool dicom = format.rfind("DICOM", 0) == 0;
  DicomHeader header;
  if (format == "NIfTI")
    io = itk::NiftiImageIO::New();
  else if (format == "NRRD")
    io = itk::NrrdImageIO::New();
  else if (dicom) {
    header = check_dicom_file(path);
    if (!transfer_syntax_supported(header.syntax)) refuse_transfer_syntax(path, header.syntax);
    io = itk::GDCMImageIO::New();
  } else {
    check_metaimage_header(path);
    io = itk::MetaImageIO::New();
  }
  Loaded out;
  LoadInfo& info = out.info;
  info.format = format;
  const DataExtent d = dicom ? DataExtent{} : data_extent(path, format);
  if (d.compression == "bzip2")
    throw Error(path + ": bzip2 encoding is not supported (mipcast reads raw and gzip NRRD)");
  std::string read_path = path;  // a header with the bad spacing replaced, when the spacing is given
  struct Remove {
    std::string file;
    ~Remove() {
      if (!file.empty()) ::unlink(file.c_str());
    }
  } patched;
  if (!d.bad_spacing.empty()) {
    if (!opt.spacing) throw Error(path + ": " + d.bad_spacing + ": not a voxel spacing; " + kSpacingOverride);
    if (format != "NIfTI") read_path = patched.file = patched_header(path, format, d);
  }
  try {
    if (!io->CanReadFile(read_path.c_str())) {
      if (!d.file.empty() && !d.compression.empty())
        inflated_size(d.file, d.stream_start, d.compression);
      else if (format == "NIfTI" && path.size() > 3 && path.compare(path.size() - 3, 3, ".gz") == 0)
        inflated_size(path, 0, "gzip");  // a stream too short or corrupt for its header to be read
      throw Error(path + ": not a readable " + format + " file");
    }
    io->SetFileName(read_path);
    io->ReadImageInformation();
    const unsigned nd = io->GetNumberOfDimensions();
    if (io->GetNumberOfComponents() != 1)
      throw Error(path + ": " + std::to_string(io->GetNumberOfComponents()) +
                  " components per voxel; only scalar volumes are supported");
    std::array<int64_t, 3> dims{1, 1, 1};
    for (unsigned a = 0; a < std::min(nd, 3u); ++a) dims[a] = int64_t(io->GetDimensions(a));
    for (unsigned a = 3; a < nd; ++a)
      if (io->GetDimensions(a) != 1)
        throw Error(path + ": " + std::to_string(nd) + "-D image; only 3-D volumes are supported");
    const IOComponent ct = io->GetComponentType();
    const size_t bytes = component_bytes(ct);
    if (!bytes) throw Error(path + ": unsupported voxel type " + io->GetComponentTypeAsString(ct));
    info.dims_as_read = dims;
    info.stored_type = io->GetComponentTypeAsString(ct);
    info.slice_count = int(dims[2]);
    // DICOM: lossy pixel data are said; the frames of a multi-frame object are stacked in order of their positions.
    std::optional<FramePlanes> planes;
    std::optional<StackOrder> frames;
    if (dicom) {
      std::string flag;
      itk::ExposeMetaData<std::string>(io->GetMetaDataDictionary(), "0028|2110", flag);
      if (lossy_pixel_data(path, header.syntax, flag)) info.warnings.push_back(lossy_warning(1, 1, header.syntax));
      if (dims[2] > 1 && (planes = read_frame_planes(path, dims[2])))
        frames = order_stack(path, "frames", true, planes->positions, planes->row, planes->col, info);
    }
    if (dicom) check_dicom_geometry(path, header, opt, info);
    std::array<double, 3> spacing{1, 1, 1};
    for (unsigned a = 0; a < std::min(nd, 3u); ++a) {
      spacing[a] = io->GetSpacing(a);
      if (frames) {  // GDCM's spacing is 1 when it cannot make sense of the frames: take all from their groups
        if (a == 2) spacing[a] = frames->spacing;
        if (a < 2 && planes->pixel_spacing.size() == 2) spacing[a] = planes->pixel_spacing[1 - a];
      }
      if (!(spacing[a] > 0) || !std::isfinite(spacing[a])) {
        if (!opt.spacing)
          throw Error(path + ": " + bad_spacing_value("the spacing along axis " + std::to_string(a), spacing[a]) +
                      ": not a voxel spacing; " + kSpacingOverride);
        spacing[a] = 1.0;  // replaced by the given spacing
      }
    }
    info.spacing_as_read = spacing;
    info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
    for (unsigned a = 0; a < std::min(nd, 3u); ++a) {
      const auto dir = io->GetDirection(a);
      for (unsigned r = 0; r < std::min<size_t>(dir.size(), 3); ++r) info.direction[r][a] = dir[r];
    }
    if (frames)
      for (int r = 0; r < 3; ++r) info.direction[r] = {planes->row[r], planes->col[r], frames->normal[r]};
    if (const std::string bad = degenerate_direction(info.direction); !bad.empty()) {
      if (!opt.spacing) throw Error(path + ": " + bad + "; " + kSpacingOverride + " with the axes as stored");
      info.warnings.push_back(bad + ": the axes taken as stored, at the given spacing");
      info.direction = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
    }
    snap_orientation(info);
    const SliceRange r = choose_slices(path, dims, bytes, info, opt);
    out.place = r.place;
    // The slices read: those asked for where the IO streams (NIfTI, uncompressed MetaImage), else all of them
    // (NRRD, compressed MetaImage, DICOM), of which the part is then taken.
    itk::ImageIORegion want(nd);
    for (unsigned a = 0; a < nd; ++a) want.SetSize(a, io->GetDimensions(a));
    want.SetIndex(2, r.first);
    want.SetSize(2, size_t(r.dims[2]));
    io->SetUseStreamedReading(bool(opt.part));
    const itk::ImageIORegion region = io->GenerateStreamableReadRegionFromRequestedRegion(want);
    if (!region.IsInside(want)) throw Error(path + ": cannot read " + format + ": unexpected region to read");
    const std::array<int64_t, 3> read_dims{dims[0], dims[1], int64_t(region.GetSize(2))};
    const bool big = format == "NRRD" ? io->GetByteOrder() == itk::IOByteOrderEnum::BigEndian : d.big_endian;
    const std::string type = raw_type_name(ct, big);
    if (!d.file.empty() && !d.compression.empty()) {
      // Compressed voxels as stored, of a whole file: the parent decompresses them in one stream, into place slice
      // by slice (the stream's length and checksum checked as it goes). Else they are all there, and no more, before
      // ITK's reader (which fills what a stream lacks) takes them.
      if (plan && d.plain && (format != "NIfTI" || d.nifti_type == ct) && !type.empty() && !opt.part) {
        *plan = VoxelPlan{d.file, d.offset, type, r.first, r.dims, spacing, d.compression, d.stream_start};
        return out;
      }
      uint64_t voxels = 1;
      for (unsigned a = 0; a < nd; ++a) voxels *= uint64_t(io->GetDimensions(a));
      check_inflated_size(d.file, d.stream_start, d.compression,
                          d.offset + voxels * (d.voxel_bytes ? d.voxel_bytes : bytes));
    } else if (!d.file.empty() && d.compression.empty()) {
      std::error_code ec;
      const uint64_t have = fs::file_size(d.file, ec),
                     slice = uint64_t(dims[0] * dims[1]) * (d.voxel_bytes ? d.voxel_bytes : bytes);
      const uint64_t need = d.offset + slice * uint64_t(region.GetIndex(2) + region.GetSize(2));
      if (ec || have < need)
        throw Error(path + ": cut short: slices " + std::to_string(region.GetIndex(2)) + ".." +
                    std::to_string(region.GetIndex(2) + region.GetSize(2) - 1) + " end at byte " +
                    std::to_string(need) +
                    (d.file == path ? ", but the file holds " : " of its data file " + d.file + ", which holds ") +
                    std::to_string(ec ? 0 : have) + " bytes");
      // Plain voxels: the parent reads them itself, the part's slices only.
      if (plan && !dicom && d.plain && (format != "NIfTI" || d.nifti_type == ct) && !type.empty()) {
        *plan = VoxelPlan{d.file, d.offset, type, r.first, r.dims, spacing, "", 0};
        return out;
      }
    }
    if (read_dims != r.dims) check_dims(path, read_dims, bytes, opt.memory_limit);  // ITK reads more than the part
    with_component_type(ct, path, [&](auto tag) {
      using T = decltype(tag);
      std::vector<T> buf(size_t(region.GetNumberOfPixels()));
      CerrCapture capture;
      io->SetIORegion(region);
      io->Read(buf.data());
      // Not for DICOM: ITK's GDCM reader throws on pixel data it cannot decode, and what GDCM prints is no error
      // (e.g. that it cannot work out the spacing of frames out of order, which mipcast takes from their positions).
      const std::string msg = capture.first_line();
      if (!msg.empty() && !dicom) throw Error(path + ": cannot read " + format + " data: " + msg);
      const size_t per = size_t(dims[0]) * size_t(dims[1]), skip = size_t(r.first - region.GetIndex(2));
      const auto slice = [&](int64_t z, T*) {
        const size_t k = skip + size_t(z);
        return buf.data() + per * (frames ? frames->order[k] : k);
      };
      slices_to_volume<T>(slice, r.dims, spacing, info, out.volume,
                          SliceOptions{.memory_limit = opt.memory_limit,
                                       .part = bool(opt.part),
                                       .threads = 1,
                                       .progress = reader_progress(opt)});
    });
  } catch (const itk::ExceptionObject& e) {
    throw Error(path + ": cannot read " + format + (dicom ? in_syntax(header.syntax) : "") + ": " + one_line(e));
  } catch (const std::bad_alloc&) {
    throw Error(path + ": out of memory while reading");
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {  // e.g. std::length_error from a parser given a corrupt header
    throw Error(path + ": cannot read " + format + ": " + e.what());
  }
  return out;
}

Loaded gdcm_read_dicom_dir(const std::string& dir, const DicomFiles& checked, const LoadOptions& opt) {
  quiet_itk();
  Loaded out;
  LoadInfo& info = out.info;
  info.format = "DICOM";
  try {
    auto names = itk::GDCMSeriesFileNames::New();
    names->SetUseSeriesDetails(false);
    // Every file's header is checked first; files in transfer syntaxes mipcast does not read are an error when
    // they belong to the series to be read, else left out with a warning.
    std::map<std::string, DicomHeader> headers;  // by lexically normal path
    std::vector<std::pair<std::string, DicomHeader>> unsupported;
    for (const auto& [path, h] : checked) {
      if (!transfer_syntax_supported(h.syntax)) unsupported.emplace_back(path, h);
      headers[fs::path(path).lexically_normal().string()] = h;
    }
    std::sort(unsupported.begin(), unsupported.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    const auto refuse_series = [&](const std::string& series) {
      for (const auto& [f, h] : unsupported)
        if (h.series_uid.empty() || h.series_uid == series) refuse_transfer_syntax(f, h.syntax);
    };
    names->SetDirectory(dir);
    const auto uids = names->GetSeriesUIDs();
    if (uids.empty()) {
      if (!unsupported.empty()) refuse_transfer_syntax(unsupported.front().first, unsupported.front().second.syntax);
      throw Error(dir + ": no DICOM series found in directory");
    }
    info.series_count = int(uids.size());
    std::string uid;
    if (!opt.series_uid.empty()) {
      if (std::find(uids.begin(), uids.end(), opt.series_uid) == uids.end()) {
        refuse_series(opt.series_uid);
        throw Error(dir + ": no series with UID " + opt.series_uid);
      }
      uid = opt.series_uid;
    } else {
      size_t best = 0;
      for (const auto& u : uids) {
        const size_t n = names->GetFileNames(u).size();
        if (n > best) {
          best = n;
          uid = u;
        }
      }
      if (uids.size() > 1)
        info.warnings.push_back(std::to_string(uids.size()) + " series in the directory: chose " + uid + " (" +
                                std::to_string(best) + " slices, the most); give another series UID to choose it");
    }
    refuse_series(uid);
    if (!unsupported.empty())
      info.warnings.push_back(std::to_string(unsupported.size()) + " files of other series left out: transfer syntax " +
                              gdcm_syntax_label(unsupported.front().second.syntax) + " is not supported");
    info.series_uid = uid;
    const std::vector<std::string> files = names->GetFileNames(uid);
    // The series scan keeps every file it read, pixel data included: give that memory back to the system
    // before the volume is allocated.
    names = nullptr;
    malloc_trim(0);

    // Header of every slice: position, orientation, size, lossy compression. The headers are read on all cores, each
    // worker with an image IO of its own; then they are taken in order, so that the error is that of a serial loop.
    struct SliceHeader {
      std::exception_ptr error;
      std::string syntax;
      int64_t fx = 0, fy = 0, frames = 1;
      bool colour = false, lossy = false;
      double sx = 0, sy = 0;
      IOComponent ct = IOComponent::UNKNOWNCOMPONENTTYPE;
      std::array<double, 3> row{}, col{}, origin{};
    };
    std::vector<SliceHeader> slice_headers(files.size());
    const int header_threads = reader_threads(files.size());
    std::vector<itk::GDCMImageIO::Pointer> ios;
    for (int t = 0; t < header_threads; ++t) ios.push_back(itk::GDCMImageIO::New());
    for_each_index(files.size(), header_threads, [&](size_t i, int w) {
      SliceHeader& sh = slice_headers[i];
      const std::string& f = files[i];
      try {
        const auto h = headers.find(fs::path(f).lexically_normal().string());
        sh.syntax = h != headers.end() ? h->second.syntax : check_dicom_file(f).syntax;
        if (!transfer_syntax_supported(sh.syntax)) return;  // refused in order below
        itk::GDCMImageIO* hio = ios[size_t(w)];
        hio->SetFileName(f);
        try {
          hio->ReadImageInformation();
        } catch (const itk::ExceptionObject& e) {
          throw Error(f + ": cannot read DICOM header: " + one_line(e));
        }
        sh.colour = hio->GetNumberOfComponents() != 1;
        if (sh.colour) return;
        sh.fx = int64_t(hio->GetDimensions(0));
        sh.fy = int64_t(hio->GetDimensions(1));
        sh.frames = hio->GetNumberOfDimensions() > 2 ? int64_t(hio->GetDimensions(2)) : 1;
        if (sh.frames > 1) return;
        sh.sx = hio->GetSpacing(0);
        sh.sy = hio->GetSpacing(1);
        sh.ct = hio->GetComponentType();
        const auto r = hio->GetDirection(0), c = hio->GetDirection(1);
        sh.row = {r[0], r[1], r[2]};
        sh.col = {c[0], c[1], c[2]};
        sh.origin = {hio->GetOrigin(0), hio->GetOrigin(1), hio->GetOrigin(2)};
        std::string flag;
        itk::ExposeMetaData<std::string>(hio->GetMetaDataDictionary(), "0028|2110", flag);
        sh.lossy = lossy_pixel_data(f, sh.syntax, flag);
      } catch (...) {
        sh.error = std::current_exception();
      }
    });
    auto io = ios.front();
    std::vector<std::string> slice_files, slice_syntaxes;
    std::vector<std::array<double, 3>> positions;
    std::array<double, 3> row{}, col{};
    int64_t nx = 0, ny = 0;
    double sx = 0, sy = 0;
    IOComponent ct = IOComponent::UNKNOWNCOMPONENTTYPE;
    size_t lossy = 0;
    std::string lossy_syntax;
    for (size_t i = 0; i < files.size(); ++i) {
      const std::string& f = files[i];
      const SliceHeader& sh = slice_headers[i];
      if (sh.error) std::rethrow_exception(sh.error);
      if (!transfer_syntax_supported(sh.syntax)) refuse_transfer_syntax(f, sh.syntax);
      if (sh.colour) throw Error(f + ": colour DICOM is not supported");
      if (const auto h = headers.find(fs::path(f).lexically_normal().string());
          sh.frames == 1 && h != headers.end() && !h->second.position.empty())
        if (const std::string bad = bad_position(h->second.position); !bad.empty())
          throw Error(f + ": Image Position (Patient) (0020,0032) " + bad);
      if (sh.frames > 1 && files.size() > 1)
        throw Error(f + ": multi-frame file inside a series of several files is not supported");
      if (sh.frames > 1) {
        // A single multi-frame file: ITK gives the volume, its functional groups the order of the frames.
        Loaded one = itk_read_file(f, "DICOM-multiframe", opt, nullptr);
        one.info.series_uid = uid;
        one.info.series_count = info.series_count;
        one.info.warnings.insert(one.info.warnings.begin(), info.warnings.begin(), info.warnings.end());
        return one;
      }
      if (slice_files.empty()) {
        nx = sh.fx;
        ny = sh.fy;
        sx = sh.sx;
        sy = sh.sy;
        ct = sh.ct;
        row = sh.row;
        col = sh.col;
      } else if (sh.fx != nx || sh.fy != ny) {
        throw Error(f + ": slice size " + std::to_string(sh.fx) + "x" + std::to_string(sh.fy) + " differs from " +
                    std::to_string(nx) + "x" + std::to_string(ny));
      } else if (sh.ct != ct) {
        throw Error(f + ": pixel type differs from the other slices of the series");
      }
      if (sh.lossy && lossy++ == 0) lossy_syntax = sh.syntax;
      slice_files.push_back(f);
      slice_syntaxes.push_back(sh.syntax);
      positions.push_back(sh.origin);
    }
    const int64_t nz = int64_t(slice_files.size());
    if (nz < 2) throw Error(dir + ": series " + uid + " has only one slice; a volume needs at least 2");
    if (lossy) info.warnings.push_back(lossy_warning(lossy, files.size(), lossy_syntax));
    const StackOrder stack = order_stack(dir, "slices of series " + uid, false, positions, row, col, info);
    const std::array<double, 3>& normal = stack.normal;
    const double sz = stack.spacing;

    const std::array<int64_t, 3> dims{nx, ny, nz};
    if (const auto h = headers.find(fs::path(slice_files.front()).lexically_normal().string()); h != headers.end())
      check_dicom_geometry(slice_files.front(), h->second, opt, info);
    const std::array<double, 3> spacing{sx, sy, sz};
    info.dims_as_read = dims;
    info.spacing_as_read = spacing;
    info.slice_count = int(nz);
    info.stored_type = io->GetComponentTypeAsString(ct);
    for (int r = 0; r < 3; ++r) {
      info.direction[r][0] = row[r];
      info.direction[r][1] = col[r];
      info.direction[r][2] = normal[r];
    }
    snap_orientation(info);
    const SliceRange r = choose_slices(dir, dims, 4, info, opt);
    out.place = r.place;
    // Slice by slice into the volume, the part's slices only: the series in its stored type (often 32-bit after
    // rescaling) is never held whole. The slices are decoded on all cores, each by an image IO of its own.
    const int threads = reader_threads(size_t(r.dims[2]));
    std::vector<itk::GDCMImageIO::Pointer> idle = ios;
    for (int t = header_threads; t < threads; ++t) idle.push_back(itk::GDCMImageIO::New());
    std::mutex idle_mutex;
    with_component_type(ct, dir, [&](auto tag) {
      using T = decltype(tag);
      auto read_slice = [&](int64_t part_z, T* scratch) -> const T* {
        const size_t k = stack.order[size_t(r.first + part_z)];
        const std::string& file = slice_files[k];
        itk::GDCMImageIO::Pointer sio;
        {
          const std::lock_guard lock(idle_mutex);
          sio = idle.back();
          idle.pop_back();
        }
        const auto give_back = [&] {
          const std::lock_guard lock(idle_mutex);
          idle.push_back(sio);
        };
        try {
          sio->SetFileName(file);
          sio->ReadImageInformation();
          if (sio->GetComponentType() != ct)
            throw Error(file + ": pixel type differs from the other slices of the series");
          read_whole(sio, scratch);
        } catch (const itk::ExceptionObject& e) {
          give_back();
          throw Error(file + ": cannot read DICOM pixel data" + in_syntax(slice_syntaxes[k]) + ": " + one_line(e));
        } catch (...) {
          give_back();
          throw;
        }
        give_back();
        return scratch;
      };
      slices_to_volume<T>(read_slice, r.dims, spacing, info, out.volume,
                          SliceOptions{.memory_limit = opt.memory_limit,
                                       .part = bool(opt.part),
                                       .threads = threads,
                                       .progress = reader_progress(opt)});
    });
  } catch (const itk::ExceptionObject& e) {
    throw Error(dir + ": cannot read DICOM series: " + one_line(e));
  } catch (const std::bad_alloc&) {
    throw Error(dir + ": out of memory while reading");
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(dir + ": cannot read DICOM series: " + e.what());
  }
  return out;
}

}  // namespace mipcast

extern "C" MIPCAST_API const mipcast::ModuleHeader* mipcast_module_itk() {
  static const mipcast::ItkModule module{
      {MIPCAST_VERSION}, &mipcast::itk_read_file, &mipcast::gdcm_read_dicom_dir, &mipcast::gdcm_syntax_label};
  return &module.header;
}
