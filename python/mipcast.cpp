// The Python module `mipcast` (docs/python.md): volumes from NumPy arrays and files, renderers and their
// images as NumPy arrays of the exact values, display windows and PNG encoding. Rendering, bricking,
// loading and converting run with the GIL released.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <array>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "mipcast/convert.hpp"
#include "mipcast/encode.hpp"
#include "mipcast/enhanced.hpp"
#include "mipcast/error.hpp"
#include "mipcast/load.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "mipcast/window.hpp"

namespace py = pybind11;
using namespace mipcast;

namespace {

/// A file that could not be read: OSError in Python.
class LoadFailure : public Error {
 public:
  using Error::Error;
};

// ---- arguments: TypeError for the wrong kind of value, ValueError (an Error) for a bad value ----

std::string type_of(py::handle h) { return py::str(py::type::handle_of(h).attr("__name__")); }

int64_t to_int(py::handle h, const std::string& name) {
  if (PyBool_Check(h.ptr()) || !PyIndex_Check(h.ptr()))
    throw py::type_error(name + ": expected an integer, got " + type_of(h));
  const auto i = py::reinterpret_steal<py::object>(PyNumber_Index(h.ptr()));
  if (!i) throw py::error_already_set();
  int overflow = 0;
  const long long v = PyLong_AsLongLongAndOverflow(i.ptr(), &overflow);
  if (overflow) throw Error(name, "out of range");
  return v;
}

int to_int32(py::handle h, const std::string& name) {
  const int64_t v = to_int(h, name);
  if (v < INT_MIN || v > INT_MAX) throw Error(name, "out of range");
  return int(v);
}

double to_double(py::handle h, const std::string& name) {
  if (PyBool_Check(h.ptr()) || !(PyFloat_Check(h.ptr()) || PyIndex_Check(h.ptr()) || PyNumber_Check(h.ptr())))
    throw py::type_error(name + ": expected a number, got " + type_of(h));
  const double v = PyFloat_AsDouble(h.ptr());
  if (v == -1.0 && PyErr_Occurred()) throw py::error_already_set();
  return v;
}

std::string to_str(py::handle h, const std::string& name) {
  if (!py::isinstance<py::str>(h)) throw py::type_error(name + ": expected a string, got " + type_of(h));
  return py::cast<std::string>(h);
}

/// The items of a list or tuple (or any sequence but a string) of exactly n values.
std::vector<py::handle> items(py::handle h, size_t n, const std::string& name, const char* what) {
  if (py::isinstance<py::str>(h) || py::isinstance<py::bytes>(h) || !PySequence_Check(h.ptr()))
    throw py::type_error(name + ": expected " + what + ", got " + type_of(h));
  const auto seq = py::reinterpret_borrow<py::sequence>(h);
  if (seq.size() != n)
    throw Error(name, std::string("expected ") + what + ", got " + std::to_string(seq.size()) + " values");
  std::vector<py::handle> out;
  for (size_t i = 0; i < n; ++i) out.push_back(seq[i]);
  return out;
}

std::array<double, 3> to_spacing(py::handle h) {
  std::array<double, 3> s;
  const auto v = items(h, 3, "spacing", "three numbers (sx, sy, sz)");
  for (int a = 0; a < 3; ++a) {
    s[a] = to_double(v[a], "spacing");
    if (!(s[a] > 0) || !std::isfinite(s[a]) || s[a] > 1e6) throw Error("spacing", "each value must be > 0 mm");
  }
  return s;
}

std::vector<std::string> to_paths(py::handle h) {
  const auto fspath = py::module_::import("os").attr("fspath");
  std::vector<std::string> paths;
  if (py::isinstance<py::list>(h) || py::isinstance<py::tuple>(h)) {
    for (auto p : py::reinterpret_borrow<py::sequence>(h)) paths.push_back(py::str(fspath(p)));
  } else {
    paths.push_back(py::str(fspath(h)));
  }
  return paths;
}

py::tuple tuple3(const auto& a) { return py::make_tuple(a[0], a[1], a[2]); }

// ---- volumes ----

/// A Python Volume: either a caller's array read in place (a VolumeBuffer: zero copy), or a volume of mipcast's
/// own (read from a file, converted from another dtype, or the phantom).
struct PyVolume {
  py::object array;           // the array a buffer volume reads (the caller's, or its C-contiguous copy)
  VolumeBuffer buf;           // a buffer volume's voxels
  std::optional<Volume> vol;  // otherwise
  LoadInfo load;              // how it was read or converted
  std::string array_dtype;    // the dtype of the array it was made from ("" for files)
  bool zero_copy = false;     // reads the caller's array itself

  const std::array<int64_t, 3>& dims() const { return vol ? vol->dims : buf.dims; }
  const std::array<double, 3>& spacing() const { return vol ? vol->spacing : buf.spacing; }
  bool is_signed() const { return vol ? vol->type == ValueType::I16 : buf.type == ScalarType::I16; }
  ValueMap map() const { return vol ? vol->map : buf.map; }
  /// The smallest and largest value (unmapped), read from the buffer each time (it is the caller's).
  std::array<int32_t, 2> range() const {
    if (vol) return {vol->value(vol->min_raw), vol->value(vol->max_raw)};
    py::gil_scoped_release unlocked;
    const size_t n = size_t(buf.dims[0]) * size_t(buf.dims[1]) * size_t(buf.dims[2]);
    auto minmax = [&](const auto* p) {
      const auto [lo, hi] = std::minmax_element(p, p + n);
      return std::array<int32_t, 2>{int32_t(*lo), int32_t(*hi)};
    };
    switch (buf.type) {
      case ScalarType::U8:
        return minmax(static_cast<const uint8_t*>(buf.data));
      case ScalarType::I16:
        return minmax(static_cast<const int16_t*>(buf.data));
      default:
        return minmax(static_cast<const uint16_t*>(buf.data));
    }
  }
};

std::string dtype_name(const py::dtype& dt) { return py::str(dt.attr("name")); }

template <class T>
void convert_array(const py::array& a, PyVolume& v, const std::array<int64_t, 3>& dims,
                   const std::array<double, 3>& spacing) {
  const T* src = static_cast<const T*>(a.data());
  v.vol.emplace();
  py::gil_scoped_release unlocked;
  convert_to_volume<T>(src, dims, spacing, v.load, *v.vol);
}

/// Volume(array, spacing): uint8, int16 and uint16 arrays are read in place when C-contiguous in native byte
/// order (else from a contiguous copy); other integer and float dtypes are converted as the CLI converts a raw
/// file of that type.
PyVolume volume_from_array(const py::array& in, const py::object& spacing, double slope, double intercept) {
  if (in.ndim() != 3)
    throw Error("array", "expected a 3-D array indexed [k, j, i] (z, y, x), got " + std::to_string(in.ndim()) + "-D");
  const py::dtype dt = in.dtype();
  const char kind = dt.kind();
  const auto size = dt.itemsize();
  const bool supported = ((kind == 'u' || kind == 'i') && (size == 1 || size == 2 || size == 4 || size == 8)) ||
                         (kind == 'f' && (size == 4 || size == 8));
  if (!supported)
    throw py::type_error("array: dtype " + dtype_name(dt) +
                         " is not supported (uint8, int16, uint16 are read in place; other integers, float32 and "
                         "float64 are converted)");
  PyVolume v;
  v.array_dtype = dtype_name(dt);
  const std::array<double, 3> sp = to_spacing(spacing);
  const std::array<int64_t, 3> dims{in.shape(2), in.shape(1), in.shape(0)};
  check_dims("array", dims, 0);  // the renderer checks the memory its blocks need
  const bool native = py::cast<bool>(dt.attr("isnative"));
  py::array a = in;
  const bool in_place = native && (in.flags() & py::array::c_style);
  if (!in_place) a = py::module_::import("numpy").attr("ascontiguousarray")(in, dt.attr("newbyteorder")("="));
  v.load.format = "array";
  v.load.stored_type = v.array_dtype;
  v.load.dims_as_read = dims;
  v.load.spacing_as_read = sp;
  v.load.has_orientation = false;
  if ((kind == 'u' && size == 1) || size == 2) {
    v.array = a;
    v.zero_copy = in_place;
    v.buf.data = a.data();
    v.buf.type = kind == 'u' ? (size == 1 ? ScalarType::U8 : ScalarType::U16) : ScalarType::I16;
    v.buf.dims = dims;
    v.buf.spacing = sp;
    v.buf.bytes = size_t(a.nbytes());
    v.buf.map.slope = slope;
    v.buf.map.intercept = intercept;
    check_buffer(v.buf);
    return v;
  }
  if (slope != 1 || intercept != 0)
    throw Error("slope", "only for uint8, int16 and uint16 arrays (a converted array's mapping is its own)");
  if (kind == 'f')
    size == 4 ? convert_array<float>(a, v, dims, sp) : convert_array<double>(a, v, dims, sp);
  else if (kind == 'u')
    size == 4 ? convert_array<uint32_t>(a, v, dims, sp) : convert_array<uint64_t>(a, v, dims, sp);
  else
    size == 1   ? convert_array<int8_t>(a, v, dims, sp)
    : size == 4 ? convert_array<int32_t>(a, v, dims, sp)
                : convert_array<int64_t>(a, v, dims, sp);
  return v;
}

LoadOptions load_options(const py::object& raw_dims, const py::object& raw_type, const py::object& spacing,
                         const py::object& series, size_t memory_limit) {
  LoadOptions o;
  if (!raw_dims.is_none()) {
    const auto v = items(raw_dims, 3, "raw_dims", "three integers (nx, ny, nz)");
    o.raw_dims = std::array<int64_t, 3>{to_int(v[0], "raw_dims"), to_int(v[1], "raw_dims"), to_int(v[2], "raw_dims")};
  }
  if (!raw_type.is_none()) o.raw_type = to_str(raw_type, "raw_type");
  if (!spacing.is_none()) o.spacing = to_spacing(spacing);
  if (!series.is_none()) o.series_uid = to_str(series, "series");
  o.memory_limit = memory_limit;
  return o;
}

// Runs f, an input's reading, with the GIL released; an input's failure (not an argument's) is a LoadFailure (OSError).
template <class F>
void reading(F&& f) {
  try {
    py::gil_scoped_release unlocked;
    f();
  } catch (const MemoryError&) {
    throw;
  } catch (const Error& e) {
    if (!e.parameter().empty()) throw;  // an argument's value: ValueError
    std::string m = e.what();
    if (const size_t at = m.find(kSpacingOverride); at != std::string::npos)
      m.replace(at, std::strlen(kSpacingOverride), "spacing=(SX, SY, SZ) overrides it");
    throw LoadFailure(m);
  }
}

PyVolume load(const py::object& path, const py::object& raw_dims, const py::object& raw_type, const py::object& spacing,
              const py::object& series, size_t memory_limit) {
  const LoadOptions o = load_options(raw_dims, raw_type, spacing, series, memory_limit);
  const std::vector<std::string> paths = to_paths(path);
  PyVolume v;
  reading([&] {
    Loaded l = load_volume(paths, o);
    v.vol.emplace(std::move(l.volume));
    v.load = std::move(l.info);
  });
  return v;
}

PyVolume phantom(const py::object& dims, const py::object& spacing) {
  const auto d = items(dims, 3, "dims", "three integers (nx, ny, nz)");
  const std::array<int64_t, 3> n{to_int(d[0], "dims"), to_int(d[1], "dims"), to_int(d[2], "dims")};
  const std::array<double, 3> sp = to_spacing(spacing);
  PyVolume v;
  {
    py::gil_scoped_release unlocked;
    v.vol.emplace(make_phantom(n, sp));
  }
  v.load.format = "phantom";
  v.load.stored_type = "int16";
  v.load.dims_as_read = n;
  v.load.spacing_as_read = sp;
  v.load.has_orientation = false;
  return v;
}

void put_map(py::dict& d, const ValueMap& m) {
  d["slope"] = m.slope;
  d["intercept"] = m.intercept;
  d["exact"] = m.exact;
}

py::dict volume_dict(const PyVolume& v) {
  py::dict d;
  d["dims"] = tuple3(v.dims());
  d["spacing"] = tuple3(v.spacing());
  d["dtype"] = v.is_signed() ? "int16" : "uint16";
  const auto r = v.range();
  const ValueMap m = v.map();
  d["min"] = m.physical(r[0]);
  d["max"] = m.physical(r[1]);
  put_map(d, m);
  const LoadInfo& i = v.load;
  d["format"] = i.format;
  d["stored_type"] = i.stored_type;
  if (!v.array_dtype.empty()) {
    d["array_dtype"] = v.array_dtype;
    d["zero_copy"] = v.zero_copy;
  }
  d["dims_as_read"] = tuple3(i.dims_as_read);
  d["spacing_as_read"] = tuple3(i.spacing_as_read);
  d["has_orientation"] = i.has_orientation;
  if (i.has_orientation) {
    d["direction"] = py::make_tuple(tuple3(i.direction[0]), tuple3(i.direction[1]), tuple3(i.direction[2]));
    d["axis_to_canonical"] = tuple3(i.axis_to_canonical);
    d["flipped"] = tuple3(i.flipped);
    d["obliquity_deg"] = i.obliquity_deg;
  }
  if (!i.series_uid.empty()) {
    d["series_uid"] = i.series_uid;
    d["series_count"] = i.series_count;
    d["slice_count"] = i.slice_count;
  }
  d["warnings"] = i.warnings;
  return d;
}

/// The volume's values as a new array [k, j, i] (int16 or uint16, as rendered).
py::array volume_values(const PyVolume& v) {
  const auto& d = v.dims();
  const std::vector<py::ssize_t> shape{d[2], d[1], d[0]};
  if (!v.vol) return py::module_::import("numpy").attr("array")(v.array, v.is_signed() ? "int16" : "uint16");
  py::array out =
      v.is_signed() ? py::array(py::dtype::of<int16_t>(), shape) : py::array(py::dtype::of<uint16_t>(), shape);
  auto* dst = static_cast<uint16_t*>(out.mutable_data());
  const uint16_t flip = v.is_signed() ? 0x8000 : 0;  // raw = value + 32768: the sign bit flipped
  py::gil_scoped_release unlocked;
  std::transform(v.vol->raw.begin(), v.vol->raw.end(), dst, [flip](uint16_t r) { return uint16_t(r ^ flip); });
  return out;
}

// ---- renderers ----

// A renderer's options from the keyword arguments Renderer, open_bricks and open share.
RendererOptions renderer_options(const std::string& level, int block, int threads, const py::object& simd,
                                 size_t memory_limit, const std::string& path) {
  RendererOptions o(parse_level(level), block, threads);
  if (!simd.is_none()) o.simd_target = to_str(simd, "simd");
  o.path = parse_path(path);
  o.memory_limit = memory_limit;
  return o;
}

Renderer make_renderer(const PyVolume& v, int block, int threads, const std::string& level, const py::object& simd,
                       size_t memory_limit, const std::string& path) {
  const RendererOptions o = renderer_options(level, block, threads, simd, memory_limit, path);
  py::gil_scoped_release unlocked;
  return v.vol ? Renderer(*v.vol, o) : Renderer(v.buf, o);
}

Renderer open_bricks(const std::string& file, int threads, const std::string& level, const py::object& simd,
                     const std::string& path) {
  const RendererOptions o = renderer_options(level, kDefaultBlock, threads, simd, 0, path);
  py::gil_scoped_release unlocked;
  return Renderer::open_bricks(file, o);
}

Renderer open_input(const py::object& input, const py::object& raw_dims, const py::object& raw_type,
                    const py::object& spacing, const py::object& series, size_t memory_limit, int block, int threads,
                    const std::string& level, const py::object& simd, const std::string& path) {
  const LoadOptions lo = load_options(raw_dims, raw_type, spacing, series, memory_limit);
  const RendererOptions o = renderer_options(level, block, threads, simd, memory_limit, path);
  const std::vector<std::string> paths = to_paths(input);
  std::unique_ptr<Renderer> r;
  reading([&] { r = open_renderer(paths, lo, o).renderer; });
  return std::move(*r);
}

py::dict renderer_dict(const Renderer& r) {
  const VolumeInfo& i = r.info();
  py::dict d;
  d["dims"] = tuple3(i.dims);
  d["spacing"] = tuple3(i.spacing);
  d["dtype"] = type_name(i.type);
  d["min"] = i.min_physical();
  d["max"] = i.max_physical();
  put_map(d, i.map);
  const Schedule& s = r.schedule();
  d["bricked"] = s.bricked;
  d["block"] = s.block;
  d["simd"] = s.simd;
  d["skipping"] = s.skipping;
  d["exchange"] = s.exchange;
  d["path"] = path_name(s.path);
  d["threads"] = r.threads();
  d["simd_target"] = r.simd_target();
  d["bricking_seconds"] = r.bricking_seconds();
  return d;
}

/// The view keyword arguments of render() and rotate() (after azimuth).
#define MIPCAST_VIEW_ARGS                                                                                             \
  py::arg("elevation") = 0.0, py::kw_only(), py::arg("size") = py::none(), py::arg("zoom") = py::none(),              \
  py::arg("mode") = "mip", py::arg("slab") = 0.0, py::arg("slab_offset") = 0.0, py::arg("crop") = py::none(),         \
  py::arg("perspective") = 0.0, py::arg("distance") = 0.0, py::arg("pixel_size") = 0.0, py::arg("sampling") = "cell", \
  py::arg("oversample") = 1, py::arg("threads") = 0, py::arg("return_stats") = false

ViewParams view_params(double azimuth, double elevation, py::handle size, py::handle zoom, const std::string& mode,
                       double slab, double slab_offset, py::handle crop, double perspective, double distance,
                       double pixel_size, const std::string& sampling, int oversample, bool fit_by_default) {
  ViewParams p;
  p.azimuth = azimuth;
  p.elevation = elevation;
  if (PyIndex_Check(size.ptr()) && !PyBool_Check(size.ptr())) {
    p.width = p.height = to_int32(size, "size");
  } else if (!size.is_none()) {
    const auto wh = items(size, 2, "size", "(width, height)");
    p.width = to_int32(wh[0], "size");
    p.height = to_int32(wh[1], "size");
  }
  if (!size.is_none() && (p.width < 1 || p.height < 1))  // 0 would ask for the default size: None does that
    throw Error("size", "width and height must be at least 1");
  if (zoom.is_none()) {  // the command's default: render fits the volume, rotate takes zoom 1
    p.zoom_fit = fit_by_default && pixel_size == 0 && perspective == 0;
  } else if (py::isinstance<py::str>(zoom)) {
    const std::string z = py::cast<std::string>(zoom);
    if (z != "fit") throw Error("zoom", "expected a number or 'fit', got '" + z + "'");
    p.zoom_fit = true;
  } else {
    p.zoom = to_double(zoom, "zoom");
  }
  p.mode = parse_mode(mode);
  p.slab = slab;
  p.slab_offset = slab_offset;
  if (!crop.is_none()) {
    const auto c = items(crop, 6, "crop", "(x0, x1, y0, y1, z0, z1)");
    p.crop = true;
    for (int a = 0; a < 3; ++a) {
      p.crop_box.lo[a] = to_int(c[size_t(2 * a)], "crop");
      p.crop_box.hi[a] = to_int(c[size_t(2 * a + 1)], "crop");
    }
  }
  p.perspective = perspective;
  p.distance = distance;
  p.pixel_size = pixel_size;
  p.sampling = parse_sampling(sampling);
  p.oversample = oversample;
  return p;
}

py::dict stats_dict(const RenderStats& s) {
  py::dict d;
  d["samples"] = s.samples;
  d["blocks_cast"] = s.blocks_cast;
  d["blocks_skipped"] = s.blocks_skipped;
  d["seconds"] = s.seconds;
  d["path"] = s.path == Path::Auto ? "reference" : path_name(s.path);
  return d;
}

/// Renders view `v` into a new (height, width) array of the exact values: int16 for signed volumes, else uint16.
/// `into`: None, or a caller's C-contiguous writable array of that dtype and shape to render into.
py::object render_view(const Renderer& r, const View& v, int threads, bool return_stats,
                       const py::object& into = py::none()) {
  const bool is_signed = r.info().type == ValueType::I16;
  const py::dtype dt = is_signed ? py::dtype::of<int16_t>() : py::dtype::of<uint16_t>();
  const std::vector<py::ssize_t> shape{v.height(), v.width()};
  py::array out;
  if (into.is_none()) {
    out = py::array(dt, shape);
  } else {
    if (!py::isinstance<py::array>(into) || !py::reinterpret_borrow<py::array>(into).dtype().is(dt))
      throw py::type_error(std::string("out: expected a NumPy array of ") + (is_signed ? "int16" : "uint16"));
    out = py::reinterpret_borrow<py::array>(into);
    if (out.ndim() != 2 || out.shape(0) != shape[0] || out.shape(1) != shape[1] ||
        !(out.flags() & py::array::c_style) || !out.writeable())
      throw Error("out", "expected a writable C-contiguous array of shape (" + std::to_string(shape[0]) + ", " +
                             std::to_string(shape[1]) + ")");
  }
  auto* px = static_cast<uint16_t*>(out.mutable_data());
  const size_t n = size_t(v.width()) * size_t(v.height());
  RenderStats s;
  {
    py::gil_scoped_release unlocked;
    RenderControl c;
    c.threads = threads;
    s = r.render_into(v, std::span<uint16_t>(px, n), c);
    if (is_signed)  // raw = value + 32768: the sign bit flipped gives the int16 value
      for (size_t i = 0; i < n; ++i) px[i] ^= 0x8000;
  }
  if (return_stats) return py::make_tuple(out, stats_dict(s));
  return out;
}

/// render(mode="vrt", ...): the float32 (height, width, 4) premultiplied RGBA image, as `mipcast render --values`.
py::object render_vrt_view(const Renderer& r, const View& v, int threads, bool return_stats, const py::object& tf,
                           double tf_shift, double tf_scale, bool shading) {
  VrtParams p;
  const bool hu = r.info().min_physical() <= -500 && r.info().min_physical() >= -3100;
  const std::string name = tf.is_none() ? (hu ? "ct-bone" : "mr-default") : py::cast<std::string>(tf);
  p.tf = moved(load_transfer_function(name), tf_shift, tf_scale);
  p.shading.on = shading;
  check_vrt_params(p);
  if (const std::string w = transfer_function_warning(p.tf, r.info()); !w.empty())
    PyErr_WarnEx(PyExc_UserWarning, w.c_str(), 1);
  py::array_t<float> out({py::ssize_t(v.height()), py::ssize_t(v.width()), py::ssize_t(4)});
  ColorResult res;
  {
    py::gil_scoped_release unlocked;
    RenderControl c;
    c.threads = threads;
    res = r.render_vrt(v, p, c);
  }
  std::copy(res.image.rgba.begin(), res.image.rgba.end(), out.mutable_data());
  if (return_stats) {
    py::dict d = stats_dict(res.stats);
    d.attr("pop")("path");  // the paths are the projections'
    return py::make_tuple(out, d);
  }
  return out;
}

/// An image's exact values as a new (height, width) array: int16 for signed volumes, else uint16.
py::array image_array(const Image& img) {
  const bool is_signed = img.type == ValueType::I16;
  py::array out(is_signed ? py::dtype::of<int16_t>() : py::dtype::of<uint16_t>(),
                std::vector<py::ssize_t>{img.height, img.width});
  auto* px = static_cast<uint16_t*>(out.mutable_data());
  for (size_t i = 0; i < img.raw.size(); ++i) px[i] = is_signed ? uint16_t(img.raw[i] ^ 0x8000) : img.raw[i];
  return out;
}

/// The depth-enhanced modes' parameters from render()'s keywords (docs/python.md).
struct EnhancedArgs {
  double depth_cue = 0.5;
  py::object threshold = py::none(), tf = py::none(), window = py::none();
  double tf_shift = 0, tf_scale = 1, mida_gamma = 0;
};

/// render(mode="dmip"|"lmip"|"mida") and depth(mode="dmip"|"lmip"): the image (and with `depth`, the depth too).
py::object render_enhanced_view(const Renderer& r, const View& v, const std::string& mode, int threads,
                                bool return_stats, const EnhancedArgs& a, bool want_depth = false) {
  RenderControl c;
  c.threads = threads;
  DepthImage d;
  RenderStats stats;
  py::object out;
  if (mode == "mida") {
    MidaParams p;
    if (!a.tf.is_none() && !a.window.is_none()) throw Error("window", "mida takes tf or window, not both");
    if (!a.tf.is_none()) {
      p.tf = moved(load_transfer_function(py::cast<std::string>(a.tf)), a.tf_shift, a.tf_scale);
    } else if (!a.window.is_none()) {
      const auto w = py::cast<std::pair<double, double>>(a.window);  // centre, width
      p.tf = grey_transfer_function(w.first - w.second / 2, w.first + w.second / 2);
    } else {
      throw Error("tf", "mode 'mida' needs a transfer function (tf=) or a grey window (window=(centre, width))");
    }
    p.gamma = a.mida_gamma;
    ColorResult res;
    {
      py::gil_scoped_release unlocked;
      res = r.render_mida(v, p, c, want_depth ? &d : nullptr);
    }
    stats = res.stats;
    if (!want_depth) {
      py::array_t<float> img({py::ssize_t(v.height()), py::ssize_t(v.width()), py::ssize_t(4)});
      std::copy(res.image.rgba.begin(), res.image.rgba.end(), img.mutable_data());
      out = img;
    }
  } else {
    RenderResult res;
    if (mode == "dmip") {
      DmipParams p;
      p.strength = a.depth_cue;
      py::gil_scoped_release unlocked;
      res = r.render_dmip(v, p, c, want_depth ? &d : nullptr);
    } else {
      LmipParams p;
      const VolumeInfo& i = r.info();
      const bool hu = i.min_physical() <= -500 && i.min_physical() >= -3100;
      p.threshold = a.threshold.is_none() ? (hu ? 150.0 : (i.min_physical() + i.max_physical()) / 2)
                                          : py::cast<double>(a.threshold);
      py::gil_scoped_release unlocked;
      res = r.render_lmip(v, p, c, want_depth ? &d : nullptr);
    }
    stats = res.stats;
    if (!want_depth) out = image_array(res.image);
  }
  if (want_depth) {
    py::array_t<float> dm({py::ssize_t(v.height()), py::ssize_t(v.width())});
    std::copy(d.mm.begin(), d.mm.end(), dm.mutable_data());
    out = dm;
  }
  if (return_stats) {
    py::dict s = stats_dict(stats);
    s.attr("pop")("path");  // the paths are the projections'
    return py::make_tuple(out, s);
  }
  return out;
}

/// r.rotate(frames=N, ...): frame i at azimuth 360 i / N, as the CLI's rotate.
struct Frames {
  py::object owner;  // keeps the renderer alive
  const Renderer* r = nullptr;
  ViewParams p;
  int frames = 0, next = 0, threads = 0;
  bool return_stats = false;

  View view(int i) const {
    ViewParams q = p;
    q.azimuth = 360.0 * i / frames;
    return r->view(q);
  }
};

// ---- images ----

/// A 2-D int16 or uint16 image array (rendered values) as an Image with mapping `map`.
Image image_of(const py::array& a, const ValueMap& map) {
  const py::dtype dt = a.dtype();
  const bool i16 = dt.is(py::dtype::of<int16_t>()), u16 = dt.is(py::dtype::of<uint16_t>());
  if (!i16 && !u16)
    throw py::type_error("img: expected int16 or uint16 values (as render returns), got " + dtype_name(dt));
  if (a.ndim() != 2) throw Error("img", "expected a 2-D image, got " + std::to_string(a.ndim()) + "-D");
  if (a.shape(0) < 1 || a.shape(1) < 1 || a.shape(0) > INT_MAX || a.shape(1) > INT_MAX)
    throw Error("img", "empty or too large");
  Image img;
  img.height = int(a.shape(0));
  img.width = int(a.shape(1));
  img.type = i16 ? ValueType::I16 : ValueType::U16;
  img.map = map;
  img.raw.resize(size_t(img.width) * size_t(img.height));
  const auto c = py::array::ensure(a, py::array::c_style);
  const auto* src = static_cast<const uint16_t*>(c.data());
  const uint16_t flip = i16 ? 0x8000 : 0;
  std::transform(src, src + img.raw.size(), img.raw.begin(), [flip](uint16_t r) { return uint16_t(r ^ flip); });
  return img;
}

/// The mapping and raw range that `volume` (a Volume, a Renderer or None) gives an image.
std::pair<ValueMap, std::optional<RawRange>> mapping_of(py::handle volume) {
  if (volume.is_none()) return {ValueMap{}, std::nullopt};
  if (py::isinstance<Renderer>(volume)) {
    const VolumeInfo& i = volume.cast<const Renderer&>().info();
    return {i.map, RawRange{i.min_raw, i.max_raw}};
  }
  if (py::isinstance<PyVolume>(volume)) {
    const auto& v = volume.cast<const PyVolume&>();
    const auto r = v.range();
    const int32_t bias = v.is_signed() ? 32768 : 0;
    return {v.map(), RawRange{uint16_t(r[0] + bias), uint16_t(r[1] + bias)}};
  }
  throw py::type_error("volume: expected a Volume, a Renderer or None, got " + type_of(volume));
}

py::array_t<uint8_t> to_array(const std::vector<uint8_t>& gray, const Image& img) {
  py::array_t<uint8_t> out({py::ssize_t(img.height), py::ssize_t(img.width)});
  std::copy(gray.begin(), gray.end(), out.mutable_data());
  return out;
}

/// The message of `e`, naming the keyword argument: the library's parameter names that a keyword spells otherwise;
/// the others it spells as the library does.
std::string message(const Error& e) {
  static const std::pair<const char*, const char*> keywords[] = {
      {"pixel size", "pixel_size"}, {"slab offset", "slab_offset"}, {"engine level", "level"},
      {"simd target", "simd"},      {"raw dims", "raw_dims"},       {"raw type", "raw_type"},
      {"transfer function", "tf"},  {"tf shift", "tf_shift"},       {"tf scale", "tf_scale"}};
  for (const auto& [param, keyword] : keywords)
    if (e.parameter() == param) return std::string(keyword) + ": " + e.detail();
  return e.what();
}

void translate(std::exception_ptr p) {
  try {
    if (p) std::rethrow_exception(p);
  } catch (const MemoryError& e) {
    PyErr_SetString(PyExc_MemoryError, message(e).c_str());
  } catch (const LoadFailure& e) {
    PyErr_SetString(PyExc_OSError, message(e).c_str());
  } catch (const Error& e) {
    PyErr_SetString(PyExc_ValueError, message(e).c_str());
  }
}

}  // namespace

PYBIND11_MODULE(mipcast, m) {
  m.doc() = "mipcast: exact maximum, minimum and average intensity projections of 16-bit volumes (docs/python.md)";
  m.attr("__version__") = MIPCAST_VERSION;
  py::register_exception_translator(translate);
  static const std::string presets_doc = "(center, width) of a named CT window in HU: " + window_preset_names();

  py::class_<PyVolume>(
      m, "Volume",
      "A volume: array[k, j, i] (z, y, x; x fastest, as NumPy and ITK order the axes) with "
      "spacing (sx, sy, sz) in mm. uint8, int16 and uint16 C-contiguous arrays are read in place "
      "(the Volume keeps a reference; changes to the array show in renderers made afterwards); "
      "other layouts are copied, other integer and float dtypes converted as the CLI converts a "
      "raw file (info() gives the mapping). slope and intercept: the physical values of a 16-bit array "
      "(physical = value * slope + intercept), for windows and info().")
      .def(py::init(&volume_from_array), py::arg("array"), py::arg("spacing") = py::make_tuple(1.0, 1.0, 1.0),
           py::kw_only(), py::arg("slope") = 1.0, py::arg("intercept") = 0.0)
      .def("info", &volume_dict, "dims, spacing, dtype, value range in physical units, mapping, and how it was read")
      .def("to_numpy", &volume_values, "The values as a new array[k, j, i] of the rendered dtype (int16 or uint16)")
      .def_property_readonly(
          "dims", [](const PyVolume& v) { return tuple3(v.dims()); }, "(nx, ny, nz)")
      .def_property_readonly(
          "shape", [](const PyVolume& v) { return py::make_tuple(v.dims()[2], v.dims()[1], v.dims()[0]); },
          "(nz, ny, nx), as the array's shape")
      .def_property_readonly(
          "spacing", [](const PyVolume& v) { return tuple3(v.spacing()); }, "(sx, sy, sz) in mm")
      .def_property_readonly(
          "array", [](const PyVolume& v) { return v.array ? v.array : py::none(); },
          "The array the volume reads in place (None for files and converted arrays)")
      .def("__repr__", [](const PyVolume& v) {
        const auto& d = v.dims();
        return "<mipcast.Volume " + std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]) +
               " " + (v.is_signed() ? "int16" : "uint16") + " (" + v.load.format + ")>";
      });

  m.def("load", &load, py::arg("path"), py::kw_only(), py::arg("raw_dims") = py::none(),
        py::arg("raw_type") = py::none(), py::arg("spacing") = py::none(), py::arg("series") = py::none(),
        py::arg("memory_limit") = 0,
        "Reads a DICOM directory, NIfTI, NRRD, MetaImage, raw file(s) or 'phantom:N' into the canonical LPS frame, "
        "as the CLI does (a list of paths: raw slices). OSError when the file cannot be read.");
  m.def("open", &open_input, py::arg("input"), py::kw_only(), py::arg("raw_dims") = py::none(),
        py::arg("raw_type") = py::none(), py::arg("spacing") = py::none(), py::arg("series") = py::none(),
        py::arg("memory_limit") = 0, py::arg("block") = kDefaultBlock, py::arg("threads") = 0,
        py::arg("level") = "parallel", py::arg("simd") = py::none(), py::arg("path") = "auto",
        "A Renderer of an input as the CLI opens it (GIL released): a brick file mapped, a raw file bricked from its "
        "mapping, other files layer by layer or whole, out of core through a temporary brick file when the bricks do "
        "not fit memory_limit (docs/api.md, \"Opening an input\"). OSError when the input cannot be read.");
  m.def("phantom", &phantom, py::arg("dims") = py::make_tuple(256, 256, 256),
        py::arg("spacing") = py::make_tuple(1.0, 1.0, 1.0), "The built-in CT angiography phantom (int16, HU)");
  m.def("simd_targets", &simd_targets, "The SIMD targets this machine supports, best first");
  m.def("tf_presets", &transfer_function_presets, "The volume rendering presets (docs/vrt.md)");
  m.def(
      "tf_json", [](const std::string& name) { return transfer_function_json(load_transfer_function(name)); },
      py::arg("name"), "A preset (or a .json file, checked) as the JSON text that render(mode='vrt', tf=...) reads");

  py::class_<Frames>(m, "Frames", "The frames of Renderer.rotate()")
      .def("__iter__", [](py::object self) { return self; })
      .def("__len__", [](const Frames& f) { return f.frames; })
      .def("__next__", [](Frames& f) {
        if (f.next >= f.frames) throw py::stop_iteration();
        const View v = f.view(f.next++);
        return render_view(*f.r, v, f.threads, f.return_stats);
      });

  py::class_<Renderer>(m, "Renderer",
                       "Bricks a volume once (GIL released); render() may be called from several threads at once.")
      .def(py::init(&make_renderer), py::arg("volume"), py::kw_only(), py::arg("block") = kDefaultBlock,
           py::arg("threads") = 0, py::arg("level") = "parallel", py::arg("simd") = py::none(),
           py::arg("memory_limit") = 0, py::arg("path") = "auto")
      .def(
          "render",
          [](const Renderer& r, double azimuth, double elevation, const py::object& size, const py::object& zoom,
             const std::string& mode, double slab, double slab_offset, const py::object& crop, double perspective,
             double distance, double pixel_size, const std::string& sampling, int oversample, int threads,
             bool return_stats, const py::object& out, const py::object& tf, double tf_shift, double tf_scale,
             bool shading, double depth_cue, const py::object& threshold, double mida_gamma, const py::object& window) {
            const bool vrt = mode == "vrt", mida = mode == "mida";
            const bool enhanced = mida || mode == "dmip" || mode == "lmip";
            if (!vrt && !mida && (!tf.is_none() || tf_shift != 0 || tf_scale != 1))
              throw Error("tf", "transfer functions are for modes 'vrt' and 'mida'");
            if (!vrt && !shading) throw Error("shading", "is for mode 'vrt'");
            if (mode != "dmip" && depth_cue != 0.5) throw Error("depth cue", "is for mode 'dmip'");
            if (mode != "lmip" && !threshold.is_none()) throw Error("threshold", "is for mode 'lmip'");
            if (!mida && (mida_gamma != 0 || !window.is_none()))
              throw Error(mida_gamma != 0 ? "mida gamma" : "window", "is for mode 'mida'");
            const View v =
                r.view(view_params(azimuth, elevation, size, zoom, vrt || enhanced ? "mip" : mode, slab, slab_offset,
                                   crop, perspective, distance, pixel_size, sampling, oversample, true));
            if (enhanced) {
              if (!out.is_none()) throw Error("out", "mode '" + mode + "' returns a new array");
              EnhancedArgs a;
              a.depth_cue = depth_cue, a.threshold = threshold, a.tf = tf, a.window = window;
              a.tf_shift = tf_shift, a.tf_scale = tf_scale, a.mida_gamma = mida_gamma;
              return render_enhanced_view(r, v, mode, threads, return_stats, a);
            }
            if (vrt) {
              if (!out.is_none()) throw Error("out", "mode 'vrt' returns a new float32 array");
              return render_vrt_view(r, v, threads, return_stats, tf, tf_shift, tf_scale, shading);
            }
            return render_view(r, v, threads, return_stats, out);
          },
          py::arg("azimuth") = 0.0, MIPCAST_VIEW_ARGS, py::arg("out") = py::none(), py::arg("tf") = py::none(),
          py::arg("tf_shift") = 0.0, py::arg("tf_scale") = 1.0, py::arg("shading") = true, py::arg("depth_cue") = 0.5,
          py::arg("threshold") = py::none(), py::arg("mida_gamma") = 0.0, py::arg("window") = py::none(),
          "One view as a (height, width) array of the exact values (int16 for signed volumes, else uint16), as "
          "`mipcast render --values`; with return_stats=True, (image, stats); `out`: an array to render into. "
          "mode='vrt': volume rendering through `tf` (a preset name or a .json file; tf_shift, tf_scale, shading), "
          "a float32 (height, width, 4) premultiplied RGBA array. mode='dmip' (depth_cue), 'lmip' (threshold): "
          "the weighted or local maxima as for 'mip'; mode='mida' (tf or window=(centre, width), mida_gamma): "
          "RGBA as for 'vrt' (docs/geometry.md)")
      .def(
          "depth",
          [](const Renderer& r, double azimuth, double elevation, const py::object& size, const py::object& zoom,
             const std::string& mode, double slab, double slab_offset, const py::object& crop, double perspective,
             double distance, double pixel_size, const std::string& sampling, int oversample, int threads,
             bool return_stats, double depth_cue, const py::object& threshold, const py::object& tf, double tf_shift,
             double tf_scale, double mida_gamma, const py::object& window) {
            const bool enhanced = mode == "dmip" || mode == "lmip" || mode == "mida";
            const View v =
                r.view(view_params(azimuth, elevation, size, zoom, enhanced ? "mip" : mode, slab, slab_offset, crop,
                                   perspective, distance, pixel_size, sampling, oversample, true));
            if (enhanced) {
              EnhancedArgs a;
              a.depth_cue = depth_cue, a.threshold = threshold, a.tf = tf, a.window = window;
              a.tf_shift = tf_shift, a.tf_scale = tf_scale, a.mida_gamma = mida_gamma;
              return render_enhanced_view(r, v, mode, threads, return_stats, a, true);
            }
            py::array_t<float> out({py::ssize_t(v.height()), py::ssize_t(v.width())});
            RenderResult res;
            DepthImage d;
            {
              py::gil_scoped_release unlocked;
              RenderControl c;
              c.threads = threads;
              res = r.render(v, c);
              d = r.depth(v, res.image, c);
            }
            std::copy(d.mm.begin(), d.mm.end(), out.mutable_data());
            if (return_stats) return py::object(py::make_tuple(out, stats_dict(res.stats)));
            return py::object(out);
          },
          py::arg("azimuth") = 0.0, MIPCAST_VIEW_ARGS, py::arg("depth_cue") = 0.5, py::arg("threshold") = py::none(),
          py::arg("tf") = py::none(), py::arg("tf_shift") = 0.0, py::arg("tf_scale") = 1.0, py::arg("mida_gamma") = 0.0,
          py::arg("window") = py::none(),
          "The depth of one MIP, MinIP, DMIP, LMIP or MIDA (where the opacity reaches 1/2) view (docs/geometry.md, "
          "\"Depth\"): a float32 (height, width) "
          "array of the "
          "distance in mm from the viewer of each pixel's sample (NaN: none), as `mipcast render --depth`; "
          "return_stats=True also gives the projection's stats")
      .def(
          "rotate",
          [](py::object self, int frames, double elevation, const py::object& size, const py::object& zoom,
             const std::string& mode, double slab, double slab_offset, const py::object& crop, double perspective,
             double distance, double pixel_size, const std::string& sampling, int oversample, int threads,
             bool return_stats) {
            if (frames < 1) throw Error("frames", "must be at least 1");
            Frames f;
            f.owner = self;
            f.r = &self.cast<const Renderer&>();
            f.p = view_params(0, elevation, size, zoom, mode, slab, slab_offset, crop, perspective, distance,
                              pixel_size, sampling, oversample, false);
            f.frames = frames;
            f.threads = threads;
            f.return_stats = return_stats;
            f.view(0);  // the view's errors now, not at the first frame
            return f;
          },
          py::arg("frames") = 36, MIPCAST_VIEW_ARGS,
          "A full turn about z: an iterator over `frames` images, frame i at azimuth 360 i / frames (as the CLI's "
          "rotate)")
      .def_static("open_bricks", &open_bricks, py::arg("path"), py::kw_only(), py::arg("threads") = 0,
                  py::arg("level") = "parallel", py::arg("simd") = py::none(), py::arg("path") = "auto",
                  "A renderer of a brick file (.mipc, docs/brickfile.md), mapped instead of loaded and bricked")
      .def(
          "save_bricks",
          [](const Renderer& r, const std::string& path, const std::string& description) {
            py::gil_scoped_release unlocked;
            r.save_bricks(path, description);
          },
          py::arg("path"), py::arg("description") = "",
          "Saves the bricked volume as a brick file that open_bricks and every mipcast command map")
      .def_property_readonly("description", &Renderer::description)
      .def("info", &renderer_dict, "The volume (dims, spacing, dtype, range, mapping) and the schedule")
      .def_property_readonly("threads", &Renderer::threads)
      .def_property_readonly("simd_target", &Renderer::simd_target)
      .def_property_readonly("bricking_seconds", &Renderer::bricking_seconds);

  m.def(
      "window",
      [](const py::array& img, double center, double width, const py::object& volume) {
        const Image im = image_of(img, mapping_of(volume).first);
        if (!(width > 0) || !std::isfinite(width) || !std::isfinite(center))
          throw Error("width", "must be a finite number > 0 (and center finite)");
        std::vector<uint8_t> gray;
        {
          py::gil_scoped_release unlocked;
          gray = window_image(im, center, width);
        }
        return to_array(gray, im);
      },
      py::arg("img"), py::arg("center"), py::arg("width"), py::kw_only(), py::arg("volume") = py::none(),
      "8-bit display image: physical values center - width/2 .. center + width/2 to 0..255 (a Volume or Renderer "
      "as `volume` gives the mapping of mapped volumes)");
  m.def(
      "default_window",
      [](const py::array& img, const std::string& mode, const py::object& volume) {
        const auto [map, range] = mapping_of(volume);
        const Window w = default_window(image_of(img, map), parse_mode(mode), range);
        return py::make_tuple(w.center, w.width);
      },
      py::arg("img"), py::kw_only(), py::arg("mode") = "mip", py::arg("volume") = py::none(),
      "(center, width): the CLI's default window of a rendered image (docs/display.md)");
  m.def(
      "window_preset",
      [](const std::string& name) {
        const Window w = window_preset(name);
        return py::make_tuple(w.center, w.width);
      },
      py::arg("name"), presets_doc.c_str());
  m.def(
      "encode_png",
      [](const py::array& img, int level) {
        if (!img.dtype().is(py::dtype::of<uint8_t>()))
          throw py::type_error("img: expected a uint8 image (as window returns), got " + dtype_name(img.dtype()));
        if (img.ndim() != 2) throw Error("img", "expected a 2-D image, got " + std::to_string(img.ndim()) + "-D");
        if (img.shape(0) < 1 || img.shape(1) < 1 || img.shape(0) > INT_MAX || img.shape(1) > INT_MAX)
          throw Error("img", "empty or too large");
        if (level < 0 || level > 9) throw Error("level", "must be in 0..9");
        const auto c = py::array::ensure(img, py::array::c_style);
        const auto* p = static_cast<const uint8_t*>(c.data());
        const size_t n = size_t(c.size());
        std::string png;
        {
          py::gil_scoped_release unlocked;
          png = encode_png(int(c.shape(1)), int(c.shape(0)), std::span<const uint8_t>(p, n), level);
        }
        return py::bytes(png);
      },
      py::arg("img"), py::arg("level") = 6, "An 8-bit gray PNG file's bytes");
}
