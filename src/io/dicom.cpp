// DICOM series: the transfer syntaxes mipcast reads, the warning for lossy pixel data and the order of a stack of
// slices or frames (the GDCM parts are in dicom_gdcm.cpp, in the ITK module).
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <numeric>
#include <optional>
#include <set>
#include <sstream>
#include <vector>

#include "mipcast/error.hpp"
#include "readers.hpp"

namespace mipcast {

namespace {

// The syntaxes the test suite reads back against an uncompressed original (tests/test_dicom_syntaxes.cpp).
const std::set<std::string>& supported_syntaxes() {
  static const std::set<std::string> s = {
      "1.2.840.10008.1.2",       // implicit VR little endian
      "1.2.840.10008.1.2.1",     // explicit VR little endian
      "1.2.840.10008.1.2.1.99",  // deflated explicit VR little endian
      "1.2.840.10008.1.2.2",     // explicit VR big endian (retired)
      "1.2.840.10008.1.2.4.50",  // JPEG baseline (lossy, 8 bits)
      "1.2.840.10008.1.2.4.51",  // JPEG extended (lossy, 12 bits)
      "1.2.840.10008.1.2.4.57",  // JPEG lossless
      "1.2.840.10008.1.2.4.70",  // JPEG lossless, first-order prediction
      "1.2.840.10008.1.2.4.80",  // JPEG-LS lossless
      "1.2.840.10008.1.2.4.81",  // JPEG-LS near-lossless
      "1.2.840.10008.1.2.4.90",  // JPEG 2000 lossless
      "1.2.840.10008.1.2.4.91",  // JPEG 2000
      "1.2.840.10008.1.2.5",     // RLE lossless
  };
  return s;
}

}  // namespace

bool transfer_syntax_supported(const std::string& uid) { return uid.empty() || supported_syntaxes().count(uid) > 0; }

void refuse_transfer_syntax(const std::string& path, const std::string& uid) {
  throw Error(path + ": transfer syntax " + syntax_label(uid) +
              " is not supported (mipcast reads native, deflated, JPEG, JPEG-LS, JPEG 2000 and RLE DICOM)");
}

namespace {

/// The numbers of a multi-valued decimal string ("0.7\\0.7"), each as strtod reads its start; none when one is no
/// finite number.
std::optional<std::vector<double>> finite_numbers(const std::string& value) {
  std::istringstream in(value);
  std::string part;
  std::vector<double> v;
  while (std::getline(in, part, '\\')) {
    char* end = nullptr;
    v.push_back(std::strtod(part.c_str(), &end));
    if (end == part.c_str() || !std::isfinite(v.back())) return std::nullopt;
  }
  return v;
}

/// An Error naming `file` unless its Pixel Spacing `value` (as stored: "0.7\\0.7") holds positive finite numbers.
void check_pixel_spacing(const std::string& file, const std::string& value) {
  const auto v = finite_numbers(value);
  if (!v || std::any_of(v->begin(), v->end(), [](double x) { return !(x > 0); }))
    throw Error(file + ": Pixel Spacing (0028,0030) is '" + value + "': not a voxel spacing; " + kSpacingOverride);
}

/// "" when an Image Orientation (Patient) `value` ("1\\0\\0\\0\\1\\0") holds two finite, non-zero, non-parallel
/// directions; else what is wrong with it.
std::string bad_orientation(const std::string& value) {
  const auto n = finite_numbers(value);
  if (!n) return "is '" + value + "': not finite numbers";
  if (n->size() != 6) return "is '" + value + "': not 6 numbers";
  const std::vector<double>& v = *n;
  const double r = std::hypot(v[0], v[1], v[2]), c = std::hypot(v[3], v[4], v[5]);
  if (!(r > 1e-6) || !(c > 1e-6)) return "is '" + value + "': a direction of zero length";
  const double x = (v[1] * v[5] - v[2] * v[4]) / (r * c), y = (v[2] * v[3] - v[0] * v[5]) / (r * c),
               z = (v[0] * v[4] - v[1] * v[3]) / (r * c);
  if (std::hypot(x, y, z) < 1e-3) return "is '" + value + "': the row and column directions are parallel";
  return "";
}

}  // namespace

std::string bad_position(const std::string& value) {
  const auto v = finite_numbers(value);
  if (!v) return "is '" + value + "': not finite numbers";
  return v->size() == 3 ? "" : "is '" + value + "': not 3 numbers";
}

void check_dicom_geometry(const std::string& file, const DicomHeader& h, const LoadOptions& opt, LoadInfo& info) {
  // GDCM takes a zero spacing for 1 mm and leaves one it cannot parse undefined; a degenerate orientation it takes
  // for the identity.
  if (!opt.spacing && !h.pixel_spacing.empty()) check_pixel_spacing(file, h.pixel_spacing);
  const std::string bad = h.orientation.empty() ? "" : bad_orientation(h.orientation);
  if (bad.empty()) return;
  if (!opt.spacing)
    throw Error(file + ": Image Orientation (Patient) (0020,0037) " + bad + "; " + kSpacingOverride +
                " with the axes as stored");
  info.warnings.push_back("Image Orientation (Patient) " + bad + ": the axes taken as stored, at the given spacing");
}

std::string lossy_warning(size_t lossy, size_t total, const std::string& syntax) {
  const bool native = syntax.empty() || syntax.rfind("1.2.840.10008.1.2.4.", 0) != 0;
  return std::to_string(lossy) + " of " + std::to_string(total) + (total == 1 ? " file holds" : " files hold") +
         (native ? " pixel data that were lossy compressed (Lossy Image Compression 01)"
                 : " lossy compressed pixel data, transfer syntax " + syntax_label(syntax)) +
         ": values may differ from the acquired images";
}

StackOrder order_stack(const std::string& name, const std::string& what, bool frames,
                       const std::vector<std::array<double, 3>>& positions, const std::array<double, 3>& row,
                       const std::array<double, 3>& col, LoadInfo& info) {
  StackOrder s;
  const auto& r = row;
  const auto& c = col;
  s.normal = {r[1] * c[2] - r[2] * c[1], r[2] * c[0] - r[0] * c[2], r[0] * c[1] - r[1] * c[0]};
  const size_t n = positions.size();
  std::vector<double> d(n);
  for (size_t i = 0; i < n; ++i)
    d[i] = positions[i][0] * s.normal[0] + positions[i][1] * s.normal[1] + positions[i][2] * s.normal[2];
  s.order.resize(n);
  std::iota(s.order.begin(), s.order.end(), size_t(0));
  std::stable_sort(s.order.begin(), s.order.end(), [&](size_t a, size_t b) { return d[a] < d[b]; });
  const size_t first = s.order.front(), last = s.order.back();
  const char* noun = frames ? "frame" : "slice";

  // Spacing from the positions; uneven gaps and gantry tilt are reported.
  s.spacing = (d[last] - d[first]) / double(n - 1);
  if (!(s.spacing > 1e-6)) throw Error(name + ": all " + what + " lie at the same position");
  double gmin = 1e300, gmax = -1e300;
  size_t distinct = 1;
  for (size_t i = 1; i < n; ++i) {
    const double g = d[s.order[i]] - d[s.order[i - 1]];
    gmin = std::min(gmin, g);
    gmax = std::max(gmax, g);
    distinct += g >= 1e-4 * s.spacing;
  }
  if (distinct < n) {
    if (frames)
      throw Error(name + ": " + std::to_string(n) + " frames at only " + std::to_string(distinct) +
                  " positions (several phases, echoes or stacks in one object) are not supported");
    info.warnings.push_back("duplicate slice positions in the series: slices stacked at the mean spacing");
  }
  if (gmax - gmin > 0.01 * s.spacing + 1e-3) {
    std::ostringstream w;
    w << "uneven " << noun << " gaps (" << gmin << ".." << gmax << " mm): " << noun
      << "s rendered at equal steps of the mean " << s.spacing << " mm";
    info.warnings.push_back(w.str());
  }
  std::array<double, 3> delta;
  for (int a = 0; a < 3; ++a) delta[a] = positions[last][a] - positions[first][a];
  const double along = d[last] - d[first];
  double lateral2 = 0;
  for (int a = 0; a < 3; ++a) lateral2 += std::pow(delta[a] - along * s.normal[a], 2);
  const double tilt = std::atan2(std::sqrt(lateral2), along) * 180.0 / M_PI;
  if (tilt > 0.1) {
    std::ostringstream w;
    w << "gantry tilt of " << tilt << " deg: " << noun << "s rendered stacked along the " << noun
      << " normal (no shear correction)";
    info.warnings.push_back(w.str());
  }
  return s;
}

}  // namespace mipcast
