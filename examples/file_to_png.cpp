// A file (or the built-in phantom) to a PNG: mipcast's shortest complete program.
//   file_to_png INPUT OUT.png      e.g. file_to_png phantom:256 mip.png
#include <iostream>
#include <mipcast/io.hpp>
#include <mipcast/renderer.hpp>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: file_to_png INPUT OUT.png\n";
    return 2;
  }
  try {
    mipcast::Loaded loaded = mipcast::load_volume({argv[1]}, {});
    const mipcast::Renderer renderer(std::move(loaded.volume));  // bricks it; the volume's memory is given back
    mipcast::ViewParams p;
    p.azimuth = 30;
    p.elevation = 20;
    p.width = p.height = 512;
    p.zoom_fit = true;
    const mipcast::RenderResult r = renderer.render(renderer.view(p));
    const mipcast::Window w =
        mipcast::default_window(r.image, p.mode, mipcast::RawRange{renderer.info().min_raw, renderer.info().max_raw});
    mipcast::write_png(argv[2], r.image.width, r.image.height, mipcast::window_image(r.image, w));
    std::cout << "rendered " << r.stats.samples << " samples in " << r.stats.seconds * 1e3 << " ms\n";
  } catch (const mipcast::Error& e) {
    std::cerr << "file_to_png: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
