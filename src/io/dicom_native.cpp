// DICOM series of native single-frame CT and MR slices, read by mipcast itself: one header walk per file (the
// element check of header_checks.cpp, which also records the image elements), on all cores, then the pixel data
// read at their offset and converted straight into place, slice by slice on all cores. The values, geometry,
// warnings and errors are those of the GDCM path in itk_readers.cpp, which reads every other series; the series
// this reader takes are those whose result it can give exactly (see native_slice), and for anything else it
// returns nothing and the GDCM path reads the directory.
#include <fcntl.h>
#include <itkImageIOBase.h>
#include <malloc.h>
#include <unistd.h>
#include <vnl/vnl_cross.h>
#include <vnl/vnl_vector.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <optional>
#include <type_traits>

#include "isolate.hpp"
#include "itk_types.hpp"
#include "mipcast/error.hpp"
#include "mipcast/threads.hpp"
#include "readers.hpp"

namespace fs = std::filesystem;

namespace mipcast {

namespace {

using IOComponent = itk::IOComponentEnum;

// The numbers of a decimal string as GDCM reads them: values separated by '\'; none when one is not a number.
std::optional<std::vector<double>> decimals(const std::string& s) {
  std::vector<double> v;
  size_t at = 0;
  while (true) {
    const size_t end = std::min(s.find('\\', at), s.size());
    const std::string item = s.substr(at, end - at);
    char* stop = nullptr;
    const double x = std::strtod(item.c_str(), &stop);
    while (stop && *stop == ' ') ++stop;
    if (stop == item.c_str() || *stop || !std::isfinite(x)) return std::nullopt;
    v.push_back(x);
    if (end == s.size()) return v;
    at = end + 1;
  }
}

// Whether GDCM takes Image Orientation (Patient) as it is: both direction cosines of unit length and orthogonal
// to each other, within 1e-3.
bool orthonormal(const std::vector<double>& o) {
  const double rr = o[0] * o[0] + o[1] * o[1] + o[2] * o[2], cc = o[3] * o[3] + o[4] * o[4] + o[5] * o[5];
  const double rc = o[0] * o[3] + o[1] * o[4] + o[2] * o[5];
  return std::fabs(rr - 1) < 1e-3 && std::fabs(cc - 1) < 1e-3 && std::fabs(rc) < 1e-3;
}

// One slice as this reader reads it, from its header.
struct NativeSlice {
  std::string file;
  std::array<double, 3> position{};
  double intercept = 0, slope = 1;
  uint64_t offset = 0;
};

// The pixel format, plane and rescale of a slice this reader reads exactly as GDCM and ITK do: a native little-endian
// Part 10 file of a CT or MR image (whose Pixel Spacing, position and orientation GDCM takes as they are), one
// grey sample of 8 or 16 bits (stored in the low bits: GDCM clears the bits above them, or extends the sign into
// them), MONOCHROME2, one frame, no overlays or lookup tables, and an orientation GDCM takes without change. Else
// none.
std::optional<NativeSlice> native_slice(const std::string& file, const DicomHeader& h) {
  if (!h.preamble || (h.syntax != "1.2.840.10008.1.2" && h.syntax != "1.2.840.10008.1.2.1")) return std::nullopt;
  if (h.sop_class != "1.2.840.10008.5.1.4.1.1.2" && h.sop_class != "1.2.840.10008.5.1.4.1.1.4") return std::nullopt;
  if (h.samples != 1 || h.photometric != "MONOCHROME2" || h.other_image_elements || !h.pixel_data) return std::nullopt;
  if (!h.frames.empty() && h.frames != "1") return std::nullopt;
  if ((h.bits_allocated != 8 && h.bits_allocated != 16) || h.bits_stored < 2 || h.bits_stored > h.bits_allocated ||
      h.high_bit + 1 != h.bits_stored || h.pixel_representation > 1 || h.rows < 2 || h.cols < 2)
    return std::nullopt;
  if (h.pixel_bytes < h.rows * h.cols * (h.bits_allocated / 8)) return std::nullopt;
  NativeSlice s;
  s.file = file;
  s.offset = h.pixel_offset;
  const auto pos = decimals(h.position), ori = decimals(h.orientation), sp = decimals(h.pixel_spacing);
  if (!pos || pos->size() != 3 || !ori || ori->size() != 6 || !sp || sp->size() != 2) return std::nullopt;
  if (!((*sp)[0] > 0) || !((*sp)[1] > 0)) return std::nullopt;
  if (!orthonormal(*ori)) return std::nullopt;  // GDCM would normalise it
  s.position = {(*pos)[0], (*pos)[1], (*pos)[2]};
  for (const auto& [text, value] : {std::pair{&h.intercept, &s.intercept}, std::pair{&h.slope, &s.slope}}) {
    if (text->empty()) continue;
    const auto v = decimals(*text);
    if (!v || v->size() != 1) return std::nullopt;
    *value = (*v)[0];
  }
  if (s.slope == 0) return std::nullopt;
  return s;
}

// The type ITK's GDCM reader gives a slice: GDCM's best fit for the rescaled values. Unrescaled values whose best
// fit is narrower than the stored pixels (8 bits stored in 16) are left to GDCM, which copies them as they are.
IOComponent component_type(const DicomHeader& h, const NativeSlice& s) {
  const IOComponent c =
      rescaled_component(h.bits_allocated, h.bits_stored, h.pixel_representation == 1, s.intercept, s.slope);
  if (s.slope == 1 && s.intercept == 0 && (c == IOComponent::UCHAR || c == IOComponent::CHAR) && h.bits_allocated != 8)
    return IOComponent::UNKNOWNCOMPONENTTYPE;
  return c;
}

// The stored values of `count` pixels as GDCM gives them: the bits above Bits Stored cleared (unsigned) or the sign
// extended into them (signed).
template <class S>
void clear_unused_bits(S* p, size_t count, int bits_stored, bool is_signed) {
  constexpr int bits = int(sizeof(S) * 8);
  if (bits_stored >= bits) return;
  using U = std::make_unsigned_t<S>;
  const U mask = U((1u << bits_stored) - 1), sign = U(1u << (bits_stored - 1));
  for (size_t i = 0; i < count; ++i) {
    U v = U(U(p[i]) & mask);
    if (is_signed && (v & sign)) v = U(v | U(~mask));
    p[i] = S(v);
  }
}

void clear_unused_bits(char* p, size_t count, const DicomHeader& h) {
  const int bs = int(h.bits_stored);
  if (h.bits_allocated == 16)
    clear_unused_bits(reinterpret_cast<uint16_t*>(p), count, bs, h.pixel_representation == 1);
  else
    clear_unused_bits(reinterpret_cast<uint8_t*>(p), count, bs, h.pixel_representation == 1);
}

void read_at(const std::string& file, uint64_t offset, char* dst, size_t bytes) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(file + ": cannot open: " + std::strerror(errno));
  size_t done = 0;
  while (done < bytes) {
    const ssize_t n = ::pread(fd, dst + done, bytes - done, off_t(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : 0;
      ::close(fd);
      throw Error(file + ": cannot read DICOM pixel data: " + (err ? std::strerror(err) : "the file was cut short"));
    }
    done += size_t(n);
  }
  ::close(fd);
}

std::optional<Loaded> native_dicom_dir(const std::string& dir, const DicomFiles& headers, const LoadOptions& opt) {
  // Series by UID, as GDCM groups them (UIDs in order; a UID as GDCM makes it, only letters, digits and dots).
  std::map<std::string, std::vector<std::pair<std::string, const DicomHeader*>>> series;
  for (const auto& [file, h] : headers) {
    if (!native_slice(file, h)) return std::nullopt;
    const std::string& u = h.series_uid;
    if (u.empty() ||
        !std::all_of(u.begin(), u.end(), [](char c) { return c == '.' || std::isalnum((unsigned char)c); }))
      return std::nullopt;
    series[u].emplace_back(file, &h);
  }
  if (series.empty()) return std::nullopt;
  Loaded out;
  LoadInfo& info = out.info;
  info.format = "DICOM";
  info.series_count = int(series.size());
  std::string uid;
  if (!opt.series_uid.empty()) {
    if (!series.count(opt.series_uid)) throw Error(dir + ": no series with UID " + opt.series_uid);
    uid = opt.series_uid;
  } else {
    size_t best = 0;
    for (const auto& [u, files] : series)
      if (files.size() > best) best = files.size(), uid = u;
    if (series.size() > 1)
      info.warnings.push_back(std::to_string(series.size()) + " series in the directory: chose " + uid + " (" +
                              std::to_string(best) + " slices, the most); give another series UID to choose it");
  }
  info.series_uid = uid;
  const auto& files = series[uid];
  if (files.size() < 2) return std::nullopt;  // the GDCM path says what is wrong with it

  // Every slice of the same size, pixel format, plane orientation, pixel spacing and type after rescaling (else the
  // GDCM path reports the file that differs).
  const DicomHeader& h0 = *files.front().second;
  std::vector<NativeSlice> slices;
  std::vector<std::array<double, 3>> positions;
  IOComponent ct = IOComponent::UNKNOWNCOMPONENTTYPE;
  size_t lossy = 0;
  for (const auto& [file, h] : files) {
    if (h->rows != h0.rows || h->cols != h0.cols || h->bits_allocated != h0.bits_allocated ||
        h->bits_stored != h0.bits_stored || h->pixel_representation != h0.pixel_representation ||
        h->orientation != h0.orientation || h->pixel_spacing != h0.pixel_spacing)
      return std::nullopt;
    slices.push_back(*native_slice(file, *h));
    const IOComponent c = component_type(*h, slices.back());
    if (c == IOComponent::UNKNOWNCOMPONENTTYPE || (ct != IOComponent::UNKNOWNCOMPONENTTYPE && c != ct))
      return std::nullopt;
    ct = c;
    positions.push_back(slices.back().position);
    lossy += h->lossy.rfind("01", 0) == 0;
  }
  if (lossy) info.warnings.push_back(lossy_warning(lossy, files.size(), h0.syntax));

  // The plane as ITK makes it from the orientation: the slice normal, then the row and column made orthogonal to it.
  const std::vector<double> ori = *decimals(h0.orientation), sp = *decimals(h0.pixel_spacing);
  vnl_vector<double> row(3), col(3);
  for (int a = 0; a < 3; ++a) row[a] = ori[size_t(a)], col[a] = ori[size_t(3 + a)];
  vnl_vector<double> normal = vnl_cross_3d(row, col);
  normal.normalize();
  row = vnl_cross_3d(col, normal).normalize();
  col = vnl_cross_3d(normal, row);
  const std::array<double, 3> r{row[0], row[1], row[2]}, c{col[0], col[1], col[2]};
  const size_t warnings_before = info.warnings.size();
  const StackOrder stack = order_stack(dir, "slices of series " + uid, false, positions, r, c, info);
  for (size_t w = warnings_before; w < info.warnings.size(); ++w)
    if (info.warnings[w].rfind("duplicate slice positions", 0) == 0) return std::nullopt;  // the order is GDCM's

  const int64_t nx = int64_t(h0.cols), ny = int64_t(h0.rows), nz = int64_t(slices.size());
  const std::array<int64_t, 3> dims{nx, ny, nz};
  const std::array<double, 3> spacing{sp[1], sp[0], stack.spacing};  // Pixel Spacing is between rows, then columns
  info.dims_as_read = dims;
  info.spacing_as_read = spacing;
  info.slice_count = int(nz);
  info.stored_type = itk::ImageIOBase::GetComponentTypeAsString(ct);
  for (int a = 0; a < 3; ++a) {
    info.direction[a][0] = r[a];
    info.direction[a][1] = c[a];
    info.direction[a][2] = stack.normal[a];
  }
  snap_orientation(info);
  const SliceRange range = choose_slices(dir, dims, 4, info, opt);
  out.place = range.place;

  // The slices on all cores: each read at its offset into a buffer of the worker's, rescaled as GDCM rescales.
  const size_t per = size_t(nx) * size_t(ny), stored = per * (h0.bits_allocated / 8);
  const int threads = reader_threads(size_t(range.dims[2]));
  with_component_type(ct, dir, [&](auto tag) {
    using T = decltype(tag);
    auto read_slice = [&](int64_t part_z, T* scratch) -> const T* {
      const NativeSlice& s = slices[stack.order[size_t(range.first + part_z)]];
      if (s.slope == 1 && s.intercept == 0 && sizeof(T) * per == stored) {  // no rescale: read as stored
        read_at(s.file, s.offset, reinterpret_cast<char*>(scratch), stored);
        clear_unused_bits(reinterpret_cast<char*>(scratch), per, h0);
        return scratch;
      }
      thread_local std::vector<char> raw;
      raw.resize(stored);
      read_at(s.file, s.offset, raw.data(), stored);
      clear_unused_bits(raw.data(), per, h0);
      rescale_stored(raw.data(), h0.bits_allocated, h0.pixel_representation == 1, per, s.intercept, s.slope, scratch);
      return scratch;
    };
    slices_to_volume<T>(read_slice, range.dims, spacing, info, out.volume,
                        SliceOptions{.memory_limit = opt.memory_limit,
                                     .part = bool(opt.part),
                                     .threads = threads,
                                     .progress = reader_progress(opt)});
  });
  return out;
}

}  // namespace

IOComponent rescaled_component(uint64_t bits_allocated, uint64_t bits_stored, bool is_signed, double intercept,
                               double slope) {
  if ((bits_allocated != 8 && bits_allocated != 16) || bits_stored < 1 || bits_stored > bits_allocated)
    return IOComponent::UNKNOWNCOMPONENTTYPE;
  if (!std::isfinite(intercept) || !std::isfinite(slope) || std::fabs(intercept) > 2147483647.0 ||
      std::fabs(slope) > 2147483647.0 || slope == 0)
    return IOComponent::UNKNOWNCOMPONENTTYPE;
  if (slope != std::trunc(slope) || intercept != std::trunc(intercept)) return IOComponent::DOUBLE;
  const double top = double((uint64_t(1) << bits_stored) - 1);
  const double stored_min = is_signed ? -std::ldexp(1.0, int(bits_stored) - 1) : 0;
  const double stored_max = is_signed ? std::ldexp(1.0, int(bits_stored) - 1) - 1 : top;
  const double a = slope * stored_min + intercept, b = slope * stored_max + intercept;
  const double lo = std::min(a, b), hi = std::max(a, b);
  if (lo >= 0) {
    if (hi <= 255) return IOComponent::UCHAR;
    if (hi <= 65535) return IOComponent::USHORT;
    if (hi <= 4294967295.0) return IOComponent::UINT;
  } else {
    if (lo >= -128 && hi <= 127) return IOComponent::CHAR;
    if (lo >= -32768 && hi <= 32767) return IOComponent::SHORT;
    if (lo >= -2147483648.0 && hi <= 2147483647.0) return IOComponent::INT;
  }
  return IOComponent::UNKNOWNCOMPONENTTYPE;
}

MIPCAST_INTERNAL_BEGIN  // the template and its instantiations that itk_types.hpp declares
    template <class T>
    void rescale_stored(const char* stored, uint64_t bits_allocated, bool is_signed, size_t count, double intercept,
                        double slope, T* out) {
  const auto run = [&](auto tag) {
    using S = decltype(tag);
    const S* in = reinterpret_cast<const S*>(stored);
    for (size_t i = 0; i < count; ++i) out[i] = T(slope * double(in[i]) + intercept);
  };
  if (bits_allocated == 16)
    is_signed ? run(int16_t{}) : run(uint16_t{});
  else
    is_signed ? run(int8_t{}) : run(uint8_t{});
}
#define MIPCAST_RESCALE_STORED(T) \
  template void rescale_stored<T>(const char*, uint64_t, bool, size_t, double, double, T*);
MIPCAST_RESCALE_STORED(uint8_t)
MIPCAST_RESCALE_STORED(int8_t)
MIPCAST_RESCALE_STORED(uint16_t)
MIPCAST_RESCALE_STORED(int16_t)
MIPCAST_RESCALE_STORED(uint32_t)
MIPCAST_RESCALE_STORED(int32_t)
MIPCAST_RESCALE_STORED(uint64_t)
MIPCAST_RESCALE_STORED(int64_t)
MIPCAST_RESCALE_STORED(float)
MIPCAST_RESCALE_STORED(double)
#undef MIPCAST_RESCALE_STORED
MIPCAST_INTERNAL_END

DicomFiles check_dicom_dir(const std::string& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_regular_file(ec)) files.push_back(e.path().string());
  std::vector<DicomHeader> headers(files.size());
  for_each_index(files.size(), reader_threads(files.size()),
                 [&](size_t i, int) { headers[i] = check_dicom_file(files[i]); });
  DicomFiles out;
  for (size_t i = 0; i < files.size(); ++i)
    if (headers[i].dicom) out.emplace_back(std::move(files[i]), std::move(headers[i]));
  return out;
}

std::optional<Loaded> read_native_dicom_dir(const std::string& dir, const DicomFiles& headers, const LoadOptions& opt) {
  try {
    auto out = native_dicom_dir(dir, headers, opt);
    malloc_trim(0);  // the workers' buffers and scratch, before the volume is bricked
    return out;
  } catch (const std::bad_alloc&) {
    throw Error(dir + ": out of memory while reading");
  }
}

}  // namespace mipcast
