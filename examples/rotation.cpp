// A full turn about z: one renderer, 36 views, frame times. Views are cheap; the bricked volume is made once.
#include <algorithm>
#include <iostream>
#include <mipcast/renderer.hpp>
#include <vector>

int main() {
  const mipcast::Renderer renderer(mipcast::make_phantom({256, 256, 200}, {0.8, 0.8, 1.0}));
  std::vector<double> ms;
  for (int i = 0; i < 36; ++i) {
    mipcast::ViewParams p;
    p.azimuth = 10.0 * i;
    p.width = p.height = 256;
    ms.push_back(renderer.render(renderer.view(p)).stats.seconds * 1e3);
  }
  std::sort(ms.begin(), ms.end());
  std::cout << "36 frames on " << renderer.threads() << " thread(s), SIMD " << renderer.simd_target() << ": median "
            << ms[18] << " ms, min " << ms.front() << " ms, max " << ms.back() << " ms\n";
  return 0;
}
