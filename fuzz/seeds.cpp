#include "fuzz/seeds.hpp"

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <map>

#include "fuzz/fuzz_input.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "tests/sample_files.hpp"

namespace fs = std::filesystem;

namespace mipcast::fuzz {

namespace {

using test::slurp;

std::string byte(char c) { return std::string(1, c); }

uint32_t le32(const std::string& b, size_t at) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = v << 8 | uint8_t(b[at + size_t(i)]);
  return v;
}

// A real slice made small: its header as it is, but Rows and Columns set to n and the pixel data cut to the central
// n x n pixels, so that a seed keeps a scanner's elements at a few KB a slice. Empty unless the file ends with
// native 16-bit pixel data of the square size its Rows and Columns (little-endian US values before it) give.
std::string shrunk_slice(std::string b, uint16_t n) {
  const std::string pixel_tag("\xE0\x7F\x10\x00", 4);
  const size_t at = b.rfind(pixel_tag);
  if (at == std::string::npos || at + 12 > b.size()) return "";
  const bool explicit_vr = b.compare(at + 4, 2, "OW") == 0 || b.compare(at + 4, 2, "OB") == 0;
  const size_t len_at = at + (explicit_vr ? 8 : 4), value = len_at + 4;
  if (le32(b, len_at) != b.size() - value) return "";
  const std::string head = b.substr(0, at);
  size_t side = 0;
  for (const char* tag : {"\x28\x00\x10\x00", "\x28\x00\x11\x00"}) {  // Rows, Columns
    const size_t t = head.find(std::string(tag, 4));
    if (t == std::string::npos || t + 10 > head.size()) return "";
    // Explicit VR: "US", a 16-bit length of 2; implicit: a 32-bit length of 2. The value follows at byte 8 either way.
    if (head.compare(t + 4, 4, std::string("US\x02\x00", 4)) != 0 &&
        head.compare(t + 4, 4, std::string("\x02\x00\x00\x00", 4)) != 0)
      return "";
    const size_t value_at = t + 8;
    const size_t was = uint8_t(b[value_at]) | size_t(uint8_t(b[value_at + 1])) << 8;
    if (side && was != side) return "";
    side = was;
    b[value_at] = char(n & 0xff);
    b[value_at + 1] = char(n >> 8);
  }
  if (side < n || b.size() - value != side * side * 2) return "";
  std::string pixels;
  const size_t first = (side - n) / 2;
  for (size_t y = first; y < first + n; ++y) pixels += b.substr(value + (y * side + first) * 2, size_t(n) * 2);
  const uint32_t len = uint32_t(pixels.size());
  for (int i = 0; i < 4; ++i) b[len_at + size_t(i)] = char(len >> (8 * i));
  return b.substr(0, value) + pixels;
}

// The first `count` slices of a real DICOM series of the shared datasets, shrunk; none when the folder is absent.
std::vector<std::string> real_slices(const std::string& series, size_t count) {
  const char* env = std::getenv("MIPCAST_DATASETS");
  const fs::path dir = fs::path(env ? env : MIPCAST_DATASETS) / series / "dicom";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return {};
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.path().extension() == ".dcm") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  std::vector<std::string> out;
  for (const auto& f : files) {
    if (out.size() == count) break;
    std::string s = shrunk_slice(slurp(f), 16);
    if (!s.empty()) out.push_back(std::move(s));
  }
  return out;
}

}  // namespace

int write_seeds(const fs::path& out) {
  const fs::path tmp = out / "_files";
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  std::map<Kind, std::vector<std::string>> seeds;

  const auto img = test::make_itk(6, 5, 4, {0.5, 0.75, 2.0});
  for (bool gz : {false, true}) {
    const std::string sub = gz ? "gz" : "plain";
    fs::create_directories(tmp / sub);
    const fs::path d = tmp / sub;
    test::write_itk(img, (d / (gz ? "in.nii.gz" : "in.nii")).string(), gz);
    test::write_itk(img, (d / "in.nrrd").string(), gz);
    test::write_itk(img, (d / "in.nhdr").string(), gz);
    test::write_itk(img, (d / "in.mha").string(), gz);
    test::write_itk(img, (d / "in.mhd").string(), gz);
    seeds[Kind::Nifti].push_back(byte(gz ? 1 : 0) + slurp(d / (gz ? "in.nii.gz" : "in.nii")));
    seeds[Kind::Nrrd].push_back(byte(0) + slurp(d / "in.nrrd"));
    seeds[Kind::Nrrd].push_back(
        byte(1) + join_parts({slurp(d / "in.nhdr"), gz ? "" : slurp(d / "in.raw"), gz ? slurp(d / "in.raw.gz") : ""}));
    seeds[Kind::MetaImage].push_back(byte(0) + slurp(d / "in.mha"));
    seeds[Kind::MetaImage].push_back(
        byte(1) + join_parts({slurp(d / "in.mhd"), gz ? "" : slurp(d / "in.raw"), gz ? slurp(d / "in.zraw") : ""}));
  }

  const fs::path dcm = tmp / "dicom";
  fs::create_directories(dcm);
  test::write_dicom_series(dcm, 3, 2.5, "1.2.826.0.1.3680043.9.9999.7");
  std::vector<std::string> slices;
  for (const auto& e : fs::directory_iterator(dcm)) slices.push_back(slurp(e.path()));
  std::sort(slices.begin(), slices.end());
  seeds[Kind::Dicom].push_back(slices.front());  // one slice: parsed whole, then refused as 2D
  seeds[Kind::DicomSeries].push_back(join_parts(slices));
  // The native reader: the series above, the same with a second series of two slices, and real slices (a CT in
  // explicit VR, an MR in implicit VR) when the shared datasets are there.
  seeds[Kind::DicomNative].push_back(join_parts(slices));
  const fs::path dcm2 = tmp / "dicom2";
  fs::create_directories(dcm2);
  test::write_dicom_series(dcm2, 2, 1.25, "1.2.826.0.1.3680043.9.9999.8", 0.5);
  std::vector<std::string> two;
  for (const auto& e : fs::directory_iterator(dcm2)) two.push_back(slurp(e.path()));
  std::sort(two.begin(), two.end());
  two.insert(two.begin(), slices.begin(), slices.end());
  seeds[Kind::DicomNative].push_back(join_parts(two));
  for (const char* series : {"lidc-idri-0001-ct-contrast", "vs-seg-mr-t1"}) {
    const auto real = real_slices(series, 3);
    if (real.size() == 3) seeds[Kind::DicomNative].push_back(join_parts(real));
  }

  // Raw: 4x3x5 big-endian uint16 in one file, and as 5 slice files.
  std::string header = {4, 0, 3, 0, 5, 0, 3, 0};
  std::vector<std::string> raw_slices;
  std::string all;
  for (int z = 0; z < 5; ++z) {
    std::string s;
    for (int i = 0; i < 12; ++i) {
      const uint16_t v = uint16_t(1000 + i + 12 * z);
      s.push_back(char(v >> 8));
      s.push_back(char(v & 0xff));
    }
    raw_slices.push_back(s);
    all += s;
  }
  seeds[Kind::Raw].push_back(header + all);
  header[7] = 1;
  seeds[Kind::Raw].push_back(header + join_parts(raw_slices));

  for (int B : {4, 9}) {  // brick files of a small volume, signed and unsigned
    Volume v = make_phantom({12, 10, 7});
    if (B == 9) {
      v = Volume();
      v.dims = {9, 8, 6};
      v.allocate("seed");
      for (size_t i = 0; i < v.raw.size(); ++i) v.raw[i] = uint16_t(i * 977);
      v.update_range();
    }
    const fs::path p = tmp / (B == 4 ? "b4.mipc" : "b9.mipc");
    Renderer(v, {EngineLevel::Parallel, B, 1}).save_bricks(p.string(), "seed");
    seeds[Kind::Brick].push_back(slurp(p));
  }

  for (const auto& args : std::vector<std::vector<std::string>>{
           {"info", "phantom:16"},
           {"render", "phantom:32x20x10", "--azimuth", "30", "--elevation", "-90", "--size", "64x48", "-o", "a.png",
            "--values", "a.npy", "--window", "400,1200", "--engine", "skipping", "--block", "16"},
           {"rotate", "in.raw", "--raw-dims", "4,3,5", "--raw-type", "u16be", "--spacing", "1,1,2", "--frames", "8",
            "-o", "out", "--zoom", "1.5", "--threads", "2", "--simd", "SSE4"},
           {"bench", "phantom:64", "--frames", "4", "--block-sizes", "16,32", "--csv", "b.csv", "--json", "b.json"},
           {"demo", "--frames", "3", "-o", "d"},
           {"rotate", "phantom:16", "--frames", "3", "--fps", "30", "-o", "turn.mp4", "--quiet"},
           {"render", "dir", "--series", "1.2.3", "--pixel-size", "0.5", "-o", "x.png"}})
    seeds[Kind::Cli].push_back(join_args(args));
  for (const char* target :
       {"/api/render?azimuth=30&elevation=20&size=16x12&format=png", "/api/render?mode=aip&slab=4&format=npy",
        "/api/render?crop=1,8,0,9,2,6&preset=bone&format=jpeg&quality=50&client=a", "/api/probe?c=3&r=4&zoom=2",
        "/api/movie?frames=3&format=gif&size=8x8", "/api/info", "/api/render?perspective=40&distance=30&window=0,100"})
    seeds[Kind::Request].emplace_back(target);
  for (const char* message : {"azimuth=30&elevation=20&size=16x12&format=jpeg&quality=70&id=1",
                              "mode=minip&slab=3&slab-offset=1&format=npy&id=x", "zoom=2&window=0,100&id=2"})
    seeds[Kind::Request].emplace_back(message);  // WebSocket messages (one starting with 'B' is sent as binary)
  for (const std::string& name : transfer_function_presets())
    seeds[Kind::Tf].push_back(transfer_function_json(transfer_function_preset(name)));

  int n = 0;
  for (const auto& [kind, list] : seeds) {
    const fs::path dir = out / kind_name(kind);
    fs::create_directories(dir);
    for (size_t i = 0; i < list.size(); ++i, ++n) {
      std::ofstream f(dir / ("seed_" + std::to_string(i)), std::ios::binary | std::ios::trunc);
      f.write(list[i].data(), std::streamsize(list[i].size()));
    }
  }
  fs::remove_all(tmp);
  return n;
}

}  // namespace mipcast::fuzz
