// A volume in the caller's memory to exact projection values in the caller's buffer: no file, no copy of the
// volume, no ITK. Prints the MIP and the AIP of a bright line through a dark cube.
#include <cstdint>
#include <iostream>
#include <mipcast/renderer.hpp>
#include <vector>

int main() {
  const int64_t n = 64;
  std::vector<int16_t> voxels(size_t(n * n * n), -1000);  // x fastest: voxels[(k * n + j) * n + i]
  for (int64_t k = 0; k < n; ++k)                         // a bright bar along z: x 31..32, y 31..32
    for (int64_t j = 31; j <= 32; ++j)
      for (int64_t i = 31; i <= 32; ++i) voxels[size_t((k * n + j) * n + i)] = 300;
  mipcast::VolumeBuffer buf;
  buf.data = voxels.data();
  buf.type = mipcast::ScalarType::I16;
  buf.dims = {n, n, n};
  buf.spacing = {0.5, 0.5, 0.5};
  buf.bytes = voxels.size() * sizeof(int16_t);
  const mipcast::Renderer renderer(buf);

  mipcast::ViewParams p;  // azimuth 0, elevation 0: looking along y, z up
  p.width = p.height = 64;
  p.pixel_size = 0.5;  // one pixel per voxel (zoom 1 would fit the volume's bounding sphere)
  std::vector<uint16_t> out(64 * 64);
  const int32_t bias = renderer.info().bias();
  for (mipcast::Mode mode : {mipcast::Mode::Mip, mipcast::Mode::Aip}) {
    p.mode = mode;
    const mipcast::RenderStats s = renderer.render_into(renderer.view(p), out);
    std::cout << mipcast::mode_name(mode) << " at the line: " << int32_t(out[32 * 64 + 32]) - bias
              << ", beside it: " << int32_t(out[32 * 64 + 10]) - bias << " (" << s.samples << " samples)\n";
  }
  return 0;
}
