// mipcast compare: one view with cell-border sampling and with trilinear sampling in the fast engine, both measured
// against a high-accuracy truth (render_accurate), written as one picture and optionally JSON (docs/quality.md).
#include "compare.hpp"

#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "mipcast/atomic_file.hpp"
#include "mipcast/error.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/vrt.hpp"
#include "mipcast/window.hpp"
#include "open.hpp"
#include "progress.hpp"

namespace mipcast::cli {

int parse_against(const std::string& s) {
  static const std::regex re(R"(trilinear:(\d{1,3}))");
  std::smatch m;
  const int n = std::regex_match(s, m, re) ? std::stoi(m[1]) : 0;
  if (n < 1 || n > kMaxOversample)
    throw Error("--against: expected trilinear:N with N in 1.." + std::to_string(kMaxOversample) + ", got '" + s + "'");
  return n;
}

namespace {

constexpr int kTimedRenders = 3;  // each sampling's render time is the median of these

/// How far one image is from another, over all their pixels.
struct Difference {
  double max_abs = 0, mean_abs = 0;  // physical units (the volume's value map)
  double psnr_db = INFINITY;         // 10 log10(range^2 / mean squared difference), range = max_raw - min_raw
  double over1 = 0, over5 = 0;       // fractions of the pixels differing by more than 1% and 5% of the window width
};

/// a and b in raw units.
Difference difference(const std::vector<double>& a, const std::vector<double>& b, const VolumeInfo& vol,
                      const Window& w) {
  Difference d;
  const double slope = std::abs(vol.map.slope), range = double(vol.max_raw) - double(vol.min_raw);
  double sum = 0, squares = 0;
  size_t n1 = 0, n5 = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double raw = std::abs(a[i] - b[i]), e = raw * slope;
    d.max_abs = std::max(d.max_abs, e);
    sum += e;
    squares += raw * raw;
    n1 += e > 0.01 * w.width;
    n5 += e > 0.05 * w.width;
  }
  const double n = double(a.size());
  d.mean_abs = sum / n;
  d.over1 = double(n1) / n;
  d.over5 = double(n5) / n;
  if (squares > 0) d.psnr_db = 10 * std::log10(range * range / (squares / n));
  return d;
}

/// One sampling rendered by the fast engine.
struct Method {
  std::string name;  // "cell", "trilinear x4"
  ViewParams params;
  Image image;
  std::vector<double> values;  // the image's raw values
  Timing time;
  Difference truth;  // against the high-accuracy truth
};

/// A square of the image: the crop shown enlarged.
struct Crop {
  int x = 0, y = 0, size = 1;
};

/// The crop of side `size` whose sum of |d| is largest (the first such in row order; the centre when d is all 0).
Crop largest_difference(const std::vector<double>& d, int w, int h, int size) {
  // Summed-area table: s[(y) * (w + 1) + x] is the sum over rows < y and columns < x.
  std::vector<double> s(size_t(w + 1) * size_t(h + 1), 0.0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      s[size_t(y + 1) * size_t(w + 1) + size_t(x + 1)] =
          d[size_t(y) * size_t(w) + size_t(x)] + s[size_t(y) * size_t(w + 1) + size_t(x + 1)] +
          s[size_t(y + 1) * size_t(w + 1) + size_t(x)] - s[size_t(y) * size_t(w + 1) + size_t(x)];
  auto at = [&](int x, int y) { return s[size_t(y) * size_t(w + 1) + size_t(x)]; };
  Crop best{(w - size) / 2, (h - size) / 2, size};
  double most = 0;
  for (int y = 0; y + size <= h; ++y)
    for (int x = 0; x + size <= w; ++x) {
      const double sum = at(x + size, y + size) - at(x, y + size) - at(x + size, y) + at(x, y);
      if (sum > most * (1 + 1e-12) + 1e-9) most = sum, best = {x, y, size};
    }
  return best;
}

/// The crop: where the images differ most as shown (values clamped to the window), else where they differ most
/// (`diff`, physical). A square of 1/8 of the image's smaller side, at least 16 pixels (or the whole side).
Crop crop_of(const Method& a, const Method& b, const std::vector<double>& diff, const VolumeInfo& vol,
             const Window& window) {
  const auto clamped = [&](double raw) {
    return std::clamp(vol.map.physical(int32_t(raw) - vol.bias()), window.lo(), window.hi());
  };
  std::vector<double> shown(diff.size());
  for (size_t i = 0; i < diff.size(); ++i) shown[i] = std::abs(clamped(a.values[i]) - clamped(b.values[i]));
  const int w = a.image.width, h = a.image.height;
  const int size = std::min({w, h, std::max(16, std::min(w, h) / 8)});
  const bool visible = std::any_of(shown.begin(), shown.end(), [](double e) { return e > 0; });
  return largest_difference(visible ? shown : diff, w, h, size);
}

/// The amplification of the difference image: the largest of 1, 2, 5, 10, 20, ... 10000 at which at most 1% of
/// the differing pixels are brighter than white (white = window width / amplification).
double amplification(const std::vector<double>& diff_physical, double window_width) {
  std::vector<double> nonzero;
  for (double e : diff_physical)
    if (e > 0) nonzero.push_back(e);
  if (nonzero.empty()) return 1;
  const size_t q = nonzero.size() * 99 / 100;
  std::nth_element(nonzero.begin(), nonzero.begin() + std::ptrdiff_t(q), nonzero.end());
  double best = 1;
  for (double decade = 1; decade <= 10000; decade *= 10)
    for (double step : {1.0, 2.0, 5.0})
      if (step * decade <= 10000 && window_width / (step * decade) >= nonzero[q]) best = step * decade;
  return best;
}

std::string fixed(double v, int digits) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(digits) << v;
  return o.str();
}

/// A number for people: 3 significant digits, at most 3 decimals.
std::string short_number(double v) {
  std::ostringstream o;
  const double a = std::abs(v);
  o << std::fixed << std::setprecision(a >= 100 || a == 0 ? 0 : a >= 10 ? 1 : a >= 1 ? 2 : 3) << v;
  return o.str();
}

std::string psnr_text(double db) { return std::isfinite(db) ? fixed(db, 2) + " dB" : "inf (equal)"; }

// ---- The picture (cairo) ----

using Surface = std::unique_ptr<cairo_surface_t, decltype(&cairo_surface_destroy)>;
using Context = std::unique_ptr<cairo_t, decltype(&cairo_destroy)>;

void check_cairo(cairo_status_t s, const std::string& path) {
  if (s != CAIRO_STATUS_SUCCESS) throw Error(path + ": cannot draw the report: " + cairo_status_to_string(s));
}

/// The surface as PNG bytes.
std::string png_of(cairo_surface_t* surface, const std::string& path) {
  cairo_surface_flush(surface);
  std::string png;
  check_cairo(cairo_surface_write_to_png_stream(
                  surface,
                  [](void* closure, const unsigned char* data, unsigned int n) {
                    static_cast<std::string*>(closure)->append(reinterpret_cast<const char*>(data), n);
                    return CAIRO_STATUS_SUCCESS;
                  },
                  &png),
              path);
  return png;
}

/// 8-bit gray values as a cairo image.
Surface gray_surface(const std::vector<uint8_t>& gray, int w, int h, const std::string& path) {
  Surface s(cairo_image_surface_create(CAIRO_FORMAT_RGB24, w, h), cairo_surface_destroy);
  check_cairo(cairo_surface_status(s.get()), path);
  cairo_surface_flush(s.get());
  unsigned char* data = cairo_image_surface_get_data(s.get());
  const int stride = cairo_image_surface_get_stride(s.get());
  for (int y = 0; y < h; ++y) {
    auto* row = reinterpret_cast<uint32_t*>(data + size_t(y) * size_t(stride));
    for (int x = 0; x < w; ++x) {
      const uint32_t g = gray[size_t(y) * size_t(w) + size_t(x)];
      row[x] = 0xff000000u | g << 16 | g << 8 | g;
    }
  }
  cairo_surface_mark_dirty(s.get());
  return s;
}

/// Paints the region (sx, sy, sw, sh) of `src` at (dx, dy), scaled by `scale` (nearest neighbour when enlarging).
void paint(cairo_t* cr, cairo_surface_t* src, double sx, double sy, double sw, double sh, double dx, double dy,
           double scale) {
  cairo_save(cr);
  cairo_rectangle(cr, dx, dy, sw * scale, sh * scale);
  cairo_clip(cr);
  cairo_translate(cr, dx, dy);
  cairo_scale(cr, scale, scale);
  cairo_set_source_surface(cr, src, -sx, -sy);
  cairo_pattern_set_filter(cairo_get_source(cr), scale >= 1 ? CAIRO_FILTER_NEAREST : CAIRO_FILTER_GOOD);
  cairo_paint(cr);
  cairo_restore(cr);
}

void text(cairo_t* cr, double x, double baseline, const std::string& s, double size) {
  cairo_set_font_size(cr, size);
  cairo_move_to(cr, x, baseline);
  cairo_show_text(cr, s.c_str());
}

double text_width(cairo_t* cr, const std::string& s, double size) {
  cairo_set_font_size(cr, size);
  cairo_text_extents_t e;
  cairo_text_extents(cr, s.c_str(), &e);
  return e.x_advance;
}

constexpr int kMargin = 10, kLabel = 26, kTitle = 30;
constexpr double kFont = 15;

/// The report's layout: 3 x 2 panels of the image's size scaled by `scale`, each with a label strip above it.
struct Layout {
  double scale = 1;
  int pw = 0, ph = 0;  // panel size
  int width = 0, height = 0;
  Layout(int w, int h) {
    const int largest = std::max(w, h);
    // Small images are enlarged by a whole factor (to about 384 pixels), large ones reduced to 1024.
    scale = largest < 384 ? std::ceil(384.0 / largest) : largest > 1024 ? 1024.0 / largest : 1.0;
    pw = int(std::lround(w * scale));
    ph = int(std::lround(h * scale));
    width = 3 * pw + 4 * kMargin;
    height = kTitle + 2 * (kLabel + ph + kMargin);
  }
  int left(int col) const { return kMargin + col * (pw + kMargin); }
  int top(int row) const { return kTitle + row * (kLabel + ph + kMargin) + kLabel; }  // the panel, under its label
  /// The crops' enlargement: a whole factor that fills the panel.
  int zoom(int crop) const { return std::max(1, std::min(pw, ph) / crop); }
};

/// Everything the picture, the JSON and the printed lines say.
struct Report {
  std::string input;
  VolumeInfo vol;
  ViewParams params;
  double pixel_mm = 0;
  std::string view, unit, window_text, window_source;
  const Method* cell = nullptr;
  const Method* other = nullptr;
  Difference between;
  double amplify = 1;
  Window window;
  Crop crop;
  int truth_oversample = 0;
  double truth_s = 0;
  double range = 0;  // the volume's value range, physical
};

std::string render_picture(const Report& rep, const Layout& L, const std::string& path) {
  const Image& a = rep.cell->image;
  const int w = a.width, h = a.height;
  Surface surface(cairo_image_surface_create(CAIRO_FORMAT_RGB24, L.width, L.height), cairo_surface_destroy);
  check_cairo(cairo_surface_status(surface.get()), path);
  Context ctx(cairo_create(surface.get()), cairo_destroy);
  cairo_t* cr = ctx.get();
  cairo_set_source_rgb(cr, 0.12, 0.12, 0.12);
  cairo_paint(cr);
  cairo_select_font_face(cr, "DejaVu Sans", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  auto label = [&](int col, int row, const std::string& s) {
    cairo_set_source_rgb(cr, 0.92, 0.92, 0.92);
    double size = kFont;
    while (size > 8 && text_width(cr, s, size) > L.pw) size -= 0.5;
    text(cr, L.left(col), L.top(row) - 8, s, size);
  };
  cairo_set_source_rgb(cr, 0.92, 0.92, 0.92);
  {
    const std::string title = rep.input + "   " + rep.view + "   window " + rep.window_text;
    double size = kFont + 1;
    while (size > 8 && text_width(cr, title, size) > L.width - 2 * kMargin) size -= 0.5;
    text(cr, kMargin, kTitle - 6, title, size);
  }
  const Surface sa = gray_surface(window_image(a, rep.window), w, h, path);
  const Surface sb = gray_surface(window_image(rep.other->image, rep.window), w, h, path);
  std::vector<uint8_t> diff(size_t(w) * size_t(h));
  const double white = rep.window.width / rep.amplify;
  for (size_t i = 0; i < diff.size(); ++i) {
    const double e = std::abs(rep.cell->values[i] - rep.other->values[i]) * std::abs(a.map.slope);
    diff[i] = uint8_t(std::lround(std::clamp(e / white, 0.0, 1.0) * 255));
  }
  const Surface sd = gray_surface(diff, w, h, path);
  const Method* m[2] = {rep.cell, rep.other};
  cairo_surface_t* images[3] = {sa.get(), sb.get(), sd.get()};
  for (int col = 0; col < 3; ++col) paint(cr, images[col], 0, 0, w, h, L.left(col), L.top(0), L.scale);
  for (int i = 0; i < 2; ++i)
    label(i, 0,
          m[i]->name + " sampling: " + fixed(m[i]->time.median() * 1e3, 2) + " ms (median of " +
              std::to_string(kTimedRenders) + ")");
  label(2, 0,
        "|" + rep.cell->name + " - " + rep.other->name + "| x " + fixed(rep.amplify, 0) +
            ", white = " + short_number(white) + " " + rep.unit);
  // Where the crop is, on the three full images.
  cairo_set_source_rgb(cr, 1.0, 0.85, 0.1);
  cairo_set_line_width(cr, 2);
  for (int col = 0; col < 3; ++col) {
    cairo_rectangle(cr, L.left(col) + rep.crop.x * L.scale - 1, L.top(0) + rep.crop.y * L.scale - 1,
                    rep.crop.size * L.scale + 2, rep.crop.size * L.scale + 2);
    cairo_stroke(cr);
  }
  // The crop, enlarged by a whole factor, for both samplings.
  const int zoom = L.zoom(rep.crop.size);
  const std::string where = "x " + std::to_string(rep.crop.x) + ".." + std::to_string(rep.crop.x + rep.crop.size - 1) +
                            ", y " + std::to_string(rep.crop.y) + ".." + std::to_string(rep.crop.y + rep.crop.size - 1);
  for (int i = 0; i < 2; ++i) {
    paint(cr, i ? sb.get() : sa.get(), rep.crop.x, rep.crop.y, rep.crop.size, rep.crop.size, L.left(i), L.top(1), zoom);
    label(i, 1,
          m[i]->name + ", " + std::to_string(zoom) +
              "x: " + (rep.between.max_abs > 0 ? "largest difference, " : "no difference; the centre, ") + where);
  }
  // The measurements.
  label(2, 1, "truth: trilinear x" + std::to_string(rep.truth_oversample) + " in double precision");
  const auto line = [&](const std::string& name, const Difference& d) {
    return name + ": max " + short_number(d.max_abs) + ", mean " + short_number(d.mean_abs) + " " + rep.unit +
           ", PSNR " + psnr_text(d.psnr_db);
  };
  const std::vector<std::string> lines = {
      line(rep.cell->name + " vs " + rep.other->name, rep.between),
      "pixels off by > 1% / 5% of the window: " + fixed(rep.between.over1 * 100, 2) + "% / " +
          fixed(rep.between.over5 * 100, 2) + "%",
      "",
      line(rep.cell->name + " vs truth", rep.cell->truth),
      line(rep.other->name + " vs truth", rep.other->truth),
      "",
      "render time, median (min..max) of " + std::to_string(kTimedRenders) + ":",
      "  " + rep.cell->name + " " + fixed(rep.cell->time.median() * 1e3, 2) + " ms (" +
          fixed(rep.cell->time.min() * 1e3, 2) + ".." + fixed(rep.cell->time.max() * 1e3, 2) + ")",
      "  " + rep.other->name + " " + fixed(rep.other->time.median() * 1e3, 2) + " ms (" +
          fixed(rep.other->time.min() * 1e3, 2) + ".." + fixed(rep.other->time.max() * 1e3, 2) + ")",
      "  truth " + fixed(rep.truth_s, 2) + " s",
      "PSNR over the volume's value range, " + short_number(rep.range) + " " + rep.unit,
  };
  double size = kFont;
  const auto fits = [&](double s) {
    if (double(lines.size()) * s * 1.45 > L.ph - 8) return false;
    for (const auto& l : lines)
      if (text_width(cr, l, s) > L.pw - 12) return false;
    return true;
  };
  while (size > 6 && !fits(size)) size -= 0.5;
  cairo_set_source_rgb(cr, 0.19, 0.19, 0.19);
  cairo_rectangle(cr, L.left(2), L.top(1), L.pw, L.ph);
  cairo_fill(cr);
  cairo_set_source_rgb(cr, 0.92, 0.92, 0.92);
  for (size_t i = 0; i < lines.size(); ++i)
    text(cr, L.left(2) + 6, L.top(1) + 4 + (double(i) + 1) * size * 1.45, lines[i], size);
  check_cairo(cairo_status(cr), path);
  return png_of(surface.get(), path);
}

using Json = nlohmann::ordered_json;

/// A number, or null when it is infinite (the PSNR of equal images).
Json number(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

Json difference_json(const Difference& d) {
  return {{"max_abs", d.max_abs},
          {"mean_abs", d.mean_abs},
          {"psnr_db", number(d.psnr_db)},
          {"over_1pct_window", d.over1},
          {"over_5pct_window", d.over5}};
}

Json timing_json(const Timing& t) {
  Json runs = Json::array();
  for (double s : t.t) runs.push_back(s * 1e3);
  return {{"median_ms", t.median() * 1e3}, {"min_ms", t.min() * 1e3}, {"max_ms", t.max() * 1e3}, {"runs_ms", runs}};
}

void print_difference(const std::string& name, const Difference& d, const std::string& unit) {
  std::cout << std::left << std::setw(28) << name << std::right << std::setw(12) << short_number(d.max_abs)
            << std::setw(12) << short_number(d.mean_abs) << std::setw(14) << psnr_text(d.psnr_db) << "  (" << unit
            << ")\n";
}

Json report_json(const Report& rep, const Layout& layout) {
  const ViewParams& p = rep.params;
  const VolumeInfo& vol = rep.vol;
  const auto panel = [&](int col, int row, int pw, int ph) { return Json{layout.left(col), layout.top(row), pw, ph}; };
  const int zoom = layout.zoom(rep.crop.size), crop_px = rep.crop.size * zoom;

  Json js = {{"input", rep.input},
             {"dims", vol.dims},
             {"spacing_mm", vol.spacing},
             {"image", {rep.cell->image.width, rep.cell->image.height}},
             {"picture", {layout.width, layout.height}},
             {"panels",  // x, y, width, height in the picture
              {{"cell", panel(0, 0, layout.pw, layout.ph)},
               {"other", panel(1, 0, layout.pw, layout.ph)},
               {"difference", panel(2, 0, layout.pw, layout.ph)},
               {"cell_crop", panel(0, 1, crop_px, crop_px)},
               {"other_crop", panel(1, 1, crop_px, crop_px)},
               {"scale", layout.scale}}},
             {"view",
              {{"azimuth", p.azimuth},
               {"elevation", p.elevation},
               {"pixel_mm", rep.pixel_mm},
               {"mode", mode_name(p.mode)},
               {"slab_mm", p.slab},
               {"slab_offset_mm", p.slab_offset},
               {"cropped", p.crop},
               {"perspective_deg", p.perspective}}},
             {"window", {{"center", rep.window.center}, {"width", rep.window.width}, {"source", rep.window_source}}},
             {"units", "physical (" + rep.unit + "): physical = value * slope + intercept"},
             {"value_map", {{"slope", vol.map.slope}, {"intercept", vol.map.intercept}}},
             {"value_range", {vol.min_physical(), vol.max_physical()}},
             {"psnr_range_raw", int(vol.max_raw) - int(vol.min_raw)},
             {"methods", Json::array()},
             {"difference", difference_json(rep.between)},
             {"difference_image", {{"amplification", rep.amplify}, {"white", rep.window.width / rep.amplify}}},
             {"crop", {{"x", rep.crop.x}, {"y", rep.crop.y}, {"size", rep.crop.size}, {"zoom", zoom}}},
             {"truth", {{"sampling", "trilinear"}, {"oversample", rep.truth_oversample}, {"seconds", rep.truth_s}}}};
  for (const Method* m : {rep.cell, rep.other})
    js["methods"].push_back({{"name", m->name},
                             {"sampling", sampling_name(m->params.sampling)},
                             {"oversample", m->params.oversample},
                             {"render", timing_json(m->time)},
                             {"vs_truth", difference_json(m->truth)}});
  return js;
}

void print_report(const Report& rep) {
  const VolumeInfo& vol = rep.vol;
  const Method& cell = *rep.cell;
  const Method& other = *rep.other;
  std::cout << "mipcast compare: " << rep.input << " (" << vol.dims[0] << "x" << vol.dims[1] << "x" << vol.dims[2]
            << ") at " << rep.view << ", window " << rep.window_text << "\n";
  std::cout << "render time (fast engine, median of " << kTimedRenders << ", min..max):";
  for (const Method* m : {rep.cell, rep.other})
    std::cout << " " << m->name << " " << fixed(m->time.median() * 1e3, 2) << " ms (" << fixed(m->time.min() * 1e3, 2)
              << ".." << fixed(m->time.max() * 1e3, 2) << ")";
  std::cout << "; " << other.name << " / cell = " << fixed(other.time.median() / cell.time.median(), 2) << "x\n";
  std::cout << "truth: trilinear x" << rep.truth_oversample << " in double precision, " << fixed(rep.truth_s, 2)
            << " s\n";
  std::cout << std::left << std::setw(28) << "" << std::right << std::setw(12) << "max abs" << std::setw(12)
            << "mean abs" << std::setw(14) << "PSNR"
            << "\n";
  print_difference(cell.name + " vs " + other.name, rep.between, rep.unit);
  print_difference(cell.name + " vs truth", cell.truth, rep.unit);
  print_difference(other.name + " vs truth", other.truth, rep.unit);
  std::cout << "PSNR over the volume's value range (" << short_number(rep.range) << " " << rep.unit
            << "); pixels where " << cell.name << " and " << other.name
            << " differ by more than 1% / 5% of the window width: " << fixed(rep.between.over1 * 100, 2) << "% / "
            << fixed(rep.between.over5 * 100, 2) << "%\n";
  const double gain = cell.truth.psnr_db - other.truth.psnr_db;
  if (std::isfinite(gain))
    std::cout << "closer to the truth: " << (gain >= 0 ? cell.name : other.name) << " (PSNR "
              << fixed(std::abs(gain), 2) << " dB higher)\n";
}

/// 8-bit RGB pixels as a cairo image.
Surface rgb_surface(const std::vector<uint8_t>& rgb, int w, int h, const std::string& path) {
  Surface s(cairo_image_surface_create(CAIRO_FORMAT_RGB24, w, h), cairo_surface_destroy);
  check_cairo(cairo_surface_status(s.get()), path);
  cairo_surface_flush(s.get());
  unsigned char* data = cairo_image_surface_get_data(s.get());
  const int stride = cairo_image_surface_get_stride(s.get());
  for (int y = 0; y < h; ++y) {
    auto* row = reinterpret_cast<uint32_t*>(data + size_t(y) * size_t(stride));
    for (int x = 0; x < w; ++x) {
      const uint8_t* p = &rgb[(size_t(y) * size_t(w) + size_t(x)) * 3];
      row[x] = 0xff000000u | uint32_t(p[0]) << 16 | uint32_t(p[1]) << 8 | p[2];
    }
  }
  cairo_surface_mark_dirty(s.get());
  return s;
}

/// compare --mode vrt: the displayed colours (over the background, in [0, 1]) of each sampling against the truth.
struct ColorMethod {
  std::string name;
  ViewParams params;
  std::vector<double> shown;  // 3 per pixel
  Timing time;
  double psnr_db = INFINITY, max_abs = 0, mean_abs = 0;  // in 8-bit levels for max and mean
};

std::vector<double> shown_colours(const float* rgba, size_t n, const std::array<float, 3>& bg) {
  std::vector<double> out(n * 3);
  for (size_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c)
      out[3 * i + size_t(c)] =
          std::clamp(double(rgba[4 * i + size_t(c)]) + (1 - double(rgba[4 * i + 3])) * bg[size_t(c)], 0.0, 1.0);
  return out;
}

int compare_vrt(const InputOptions& in, const RenderOptions& r, const std::string& against, int truth_oversample,
                const std::string& json) {
  check_output_dir(r.output);
  if (!json.empty()) check_output_dir(json);
  const int oversample = parse_against(against);
  const ViewParams p = view_params(r, true);
  std::vector<ColorMethod> methods(2);
  methods[0].name = p.sampling == Sampling::Trilinear ? "trilinear x" + std::to_string(p.oversample) : "cell";
  methods[0].params = p;
  methods[1].name = "trilinear x" + std::to_string(oversample);
  methods[1].params = p;
  methods[1].params.sampling = Sampling::Trilinear;
  methods[1].params.oversample = oversample;
  ViewParams truth_params = p;
  truth_params.sampling = Sampling::Trilinear;
  truth_params.oversample = truth_oversample;
  const RendererOptions eo = engine_options(r, in);
  Loaded l = load(in);
  const VolumeInfo vol = volume_info(l.volume);
  std::string warning;
  const VrtParams vp = vrt_params(r, vol, warning);
  if (!warning.empty()) std::cerr << "mipcast: warning: " << warning << "\n";
  for (const ColorMethod& m : methods) make_view(vol.dims, vol.spacing, m.params);
  const ViewSetup truth_view = make_view(vol.dims, vol.spacing, truth_params);
  std::vector<double> truth_rgba;
  const auto t_truth = std::chrono::steady_clock::now();
  {
    ProgressBar bar("truth (trilinear x" + std::to_string(truth_oversample) + ", double precision)");
    AccurateOptions ao;
    ao.threads = eo.threads;
    ao.progress = [&](double f) {
      if (seconds_since(t_truth) > 1) bar.update(f);
    };
    truth_rgba = render_vrt_accurate(l.volume, truth_view, vp, ao);
  }
  const double truth_s = seconds_since(t_truth);
  const size_t n = size_t(truth_view.width) * size_t(truth_view.height);
  const std::vector<float> tf32(truth_rgba.begin(), truth_rgba.end());
  const std::vector<double> truth = shown_colours(tf32.data(), n, vp.background);
  const std::unique_ptr<Renderer> engine = make_renderer(std::move(l.volume), eo);
  std::vector<View> views;
  for (ColorMethod& m : methods) {
    views.push_back(engine->view(m.params));
    const ColorResult res = engine->render_vrt(views.back(), vp);
    m.shown = shown_colours(res.image.rgba.data(), n, vp.background);
  }
  for (int i = 0; i < kTimedRenders; ++i)
    for (size_t j = 0; j < methods.size(); ++j) {
      const size_t k = (j + size_t(i)) % methods.size();
      const auto t0 = std::chrono::steady_clock::now();
      engine->render_vrt(views[k], vp);
      methods[k].time.vrt = true;
      methods[k].time.add(seconds_since(t0), Path::Auto);
    }
  std::vector<std::vector<double>> errors;
  for (ColorMethod& m : methods) {
    double squares = 0, sum = 0;
    std::vector<double> e(n);
    for (size_t i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) {
        const double d = std::abs(m.shown[3 * i + size_t(c)] - truth[3 * i + size_t(c)]);
        squares += d * d;
        sum += d;
        m.max_abs = std::max(m.max_abs, d * 255);
        e[i] = std::max(e[i], d);
      }
    m.mean_abs = sum / double(3 * n) * 255;
    if (squares > 0) m.psnr_db = 10 * std::log10(1 / (squares / double(3 * n)));
    errors.push_back(std::move(e));
  }
  // The picture: truth and the two samplings above, their differences from the truth (amplified) below.
  const int w = truth_view.width, h = truth_view.height;
  const Layout L(w, h);
  Surface surface(cairo_image_surface_create(CAIRO_FORMAT_RGB24, L.width, L.height), cairo_surface_destroy);
  check_cairo(cairo_surface_status(surface.get()), r.output);
  Context ctx(cairo_create(surface.get()), cairo_destroy);
  cairo_t* cr = ctx.get();
  cairo_set_source_rgb(cr, 0.12, 0.12, 0.12);
  cairo_paint(cr);
  cairo_select_font_face(cr, "DejaVu Sans", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  auto label = [&](int col, int row, const std::string& t) {
    cairo_set_source_rgb(cr, 0.92, 0.92, 0.92);
    double size = kFont;
    while (size > 8 && text_width(cr, t, size) > L.pw) size -= 0.5;
    text(cr, L.left(col), L.top(row) - 8, t, size);
  };
  auto to8 = [](const std::vector<double>& v) {
    std::vector<uint8_t> o(v.size());
    for (size_t i = 0; i < v.size(); ++i) o[i] = uint8_t(std::lround(v[i] * 255));
    return o;
  };
  std::ostringstream view_text;
  view_text << w << "x" << h << ", azimuth " << p.azimuth << ", elevation " << p.elevation << ", vrt " << vp.tf.name
            << (vp.shading.on ? ", shaded" : ", unshaded");
  if (p.perspective > 0) view_text << ", perspective " << p.perspective << " deg";
  cairo_set_source_rgb(cr, 0.92, 0.92, 0.92);
  text(cr, kMargin, kTitle - 6, in.inputs.front() + "   " + view_text.str(), kFont + 1);
  const Surface st = rgb_surface(to8(truth), w, h, r.output);
  paint(cr, st.get(), 0, 0, w, h, L.left(0), L.top(0), L.scale);
  label(0, 0, "truth: trilinear x" + std::to_string(truth_oversample) + ", double precision");
  std::vector<double> all;
  for (const auto& e : errors) all.insert(all.end(), e.begin(), e.end());
  const double amplify = amplification(all, 1.0);
  for (size_t j = 0; j < methods.size(); ++j) {
    const ColorMethod& m = methods[j];
    const Surface sm = rgb_surface(to8(m.shown), w, h, r.output);
    paint(cr, sm.get(), 0, 0, w, h, L.left(int(j) + 1), L.top(0), L.scale);
    label(int(j) + 1, 0, m.name + ": " + fixed(m.time.median() * 1e3, 2) + " ms, PSNR " + psnr_text(m.psnr_db));
    std::vector<uint8_t> d(n);
    for (size_t i = 0; i < n; ++i) d[i] = uint8_t(std::lround(std::clamp(errors[j][i] * amplify, 0.0, 1.0) * 255));
    const Surface sd = gray_surface(d, w, h, r.output);
    paint(cr, sd.get(), 0, 0, w, h, L.left(int(j) + 1), L.top(1), L.scale);
    label(int(j) + 1, 1, "|" + m.name + " - truth| x " + fixed(amplify, 0) + " (largest channel)");
  }
  check_cairo(cairo_status(cr), r.output);
  const std::string png = png_of(surface.get(), r.output);
  Json js = {{"input", in.inputs.front()},
             {"dims", vol.dims},
             {"image", {w, h}},
             {"view", {{"azimuth", p.azimuth}, {"elevation", p.elevation}, {"perspective_deg", p.perspective}}},
             {"vrt", {{"tf", vp.tf.name}, {"shading", vp.shading.on}}},
             {"units", "displayed colour over the background, channels in 0..1; max and mean in 8-bit levels"},
             {"truth", {{"sampling", "trilinear"}, {"oversample", truth_oversample}, {"seconds", truth_s}}},
             {"methods", Json::array()}};
  for (const ColorMethod& m : methods)
    js["methods"].push_back({{"name", m.name},
                             {"sampling", sampling_name(m.params.sampling)},
                             {"oversample", m.params.oversample},
                             {"render", timing_json(m.time)},
                             {"vs_truth",
                              {{"psnr_db", std::isfinite(m.psnr_db) ? Json(m.psnr_db) : Json(nullptr)},
                               {"max_abs", m.max_abs},
                               {"mean_abs", m.mean_abs}}}});
  AtomicFile picture(r.output);
  picture.write(png.data(), png.size());
  std::unique_ptr<AtomicFile> js_file;
  if (!json.empty()) {
    js_file = std::make_unique<AtomicFile>(json);
    const std::string t = js.dump(2) + "\n";
    js_file->write(t.data(), t.size());
  }
  std::cout << "mipcast compare: " << in.inputs.front() << " at " << view_text.str() << "\n";
  std::cout << "truth: trilinear x" << truth_oversample << " in double precision, " << fixed(truth_s, 2) << " s\n";
  for (const ColorMethod& m : methods)
    std::cout << std::left << std::setw(16) << m.name << std::right << " PSNR " << psnr_text(m.psnr_db)
              << ", max |difference| " << fixed(m.max_abs, 1) << " and mean " << fixed(m.mean_abs, 2)
              << " of 255 levels; render " << fixed(m.time.median() * 1e3, 2) << " ms (median of " << kTimedRenders
              << ")\n";
  picture.commit();
  if (js_file) js_file->commit();
  std::cout << "wrote " << r.output << (json.empty() ? "" : " and " + json) << "\n";
  return 0;
}

}  // namespace

int cmd_compare(const InputOptions& in, const RenderOptions& r, const std::string& against, int truth_oversample,
                const std::string& json) {
  if (r.vrt()) return compare_vrt(in, r, against, truth_oversample, json);
  check_output_dir(r.output);
  if (!json.empty()) check_output_dir(json);
  const int oversample = parse_against(against);
  const ViewParams p = view_params(r, true);  // render's defaults: zoom to fit
  std::vector<Method> methods(2);
  methods[0].name = "cell";
  methods[0].params = p;
  methods[1].name = "trilinear x" + std::to_string(oversample);
  methods[1].params = p;
  methods[1].params.sampling = Sampling::Trilinear;
  methods[1].params.oversample = oversample;
  ViewParams truth_params = p;
  truth_params.sampling = Sampling::Trilinear;
  truth_params.oversample = truth_oversample;
  const RendererOptions eo = engine_options(r, in);

  Loaded l = load(in);
  const VolumeInfo vol = volume_info(l.volume);
  warn_preset(r, in.inputs.front(), vol);
  for (const Method& m : methods) make_view(vol.dims, vol.spacing, m.params);  // the view's errors before the work
  const ViewSetup truth_view = make_view(vol.dims, vol.spacing, truth_params);

  // The truth first: it needs the volume, which the renderer then takes over.
  std::vector<double> truth;
  const auto t_truth = std::chrono::steady_clock::now();
  {
    ProgressBar bar("truth (trilinear x" + std::to_string(truth_oversample) + ", double precision)");
    AccurateOptions ao;
    ao.threads = eo.threads;
    ao.progress = [&](double f) {
      if (seconds_since(t_truth) > 1) bar.update(f);
    };
    truth = render_accurate(l.volume, truth_view, ao);
  }
  const double truth_s = seconds_since(t_truth);
  const std::unique_ptr<Renderer> engine = make_renderer(std::move(l.volume), eo);

  // A first render of each (the images), then the timed ones, alternating so both see the same machine.
  std::vector<View> views;
  for (Method& m : methods) {
    views.push_back(engine->view(m.params));
    m.image = engine->render(views.back()).image;
    m.values.assign(m.image.raw.begin(), m.image.raw.end());
  }
  for (int i = 0; i < kTimedRenders; ++i)
    for (size_t j = 0; j < methods.size(); ++j) {
      const size_t k = (j + size_t(i)) % methods.size();
      const auto t0 = std::chrono::steady_clock::now();
      const RenderResult res = engine->render(views[k]);
      methods[k].time.add(seconds_since(t0), res.stats.path);
    }

  const Method& cell = methods[0];
  const Method& other = methods[1];
  const Window window = display_window(r, cell.image, vol);
  const std::string window_source = !r.preset.empty()   ? "preset " + r.preset
                                    : !r.window.empty() ? "--window"
                                                        : "default, from the cell image";
  Report rep;
  rep.input = in.inputs.front();
  rep.vol = vol;
  rep.params = p;
  rep.pixel_mm = views[0].setup().pixel;
  rep.window_source = window_source;
  rep.cell = &cell;
  rep.other = &other;
  rep.window = window;
  rep.unit = looks_like_hu(vol.min_physical()) ? "HU" : "units";
  rep.truth_oversample = truth_oversample;
  rep.truth_s = truth_s;
  rep.range = std::abs(vol.max_physical() - vol.min_physical());
  rep.between = difference(cell.values, other.values, vol, window);
  for (Method& m : methods) m.truth = difference(m.values, truth, vol, window);
  const int w = cell.image.width, h = cell.image.height;
  std::vector<double> diff(cell.values.size());
  for (size_t i = 0; i < diff.size(); ++i)
    diff[i] = std::abs(cell.values[i] - other.values[i]) * std::abs(vol.map.slope);
  rep.amplify = amplification(diff, window.width);
  rep.crop = crop_of(cell, other, diff, vol, window);
  {
    std::ostringstream v;
    v << w << "x" << h << ", azimuth " << p.azimuth << ", elevation " << p.elevation << ", " << mode_name(p.mode);
    if (p.slab > 0) v << ", slab " << p.slab << " mm";
    if (p.crop) v << ", cropped";
    if (p.perspective > 0) v << ", perspective " << p.perspective << " deg";
    rep.view = v.str();
    std::ostringstream win;
    win << short_number(window.center) << " / " << short_number(window.width) << " " << rep.unit << " ("
        << window_source << ")";
    rep.window_text = win.str();
  }
  const Layout layout(w, h);
  const std::string png = render_picture(rep, layout, r.output);
  const Json js = report_json(rep, layout);

  // Both outputs are complete before either replaces a file.
  AtomicFile picture(r.output);
  picture.write(png.data(), png.size());
  std::unique_ptr<AtomicFile> js_file;
  if (!json.empty()) {
    js_file = std::make_unique<AtomicFile>(json);
    const std::string s = js.dump(2) + "\n";
    js_file->write(s.data(), s.size());
  }

  print_report(rep);
  picture.commit();
  if (js_file) js_file->commit();
  std::cout << "wrote " << r.output << (json.empty() ? "" : " and " + json) << "\n";
  return 0;
}

}  // namespace mipcast::cli
