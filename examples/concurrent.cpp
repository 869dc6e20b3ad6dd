// Concurrent renders of one bricked volume: render() is const and thread-safe, so several threads (a server's
// clients, a GUI's views) share one renderer. Each render here takes one worker thread; a cancelled render stops.
#include <atomic>
#include <iostream>
#include <mipcast/error.hpp>
#include <mipcast/renderer.hpp>
#include <thread>
#include <vector>

int main() {
  const mipcast::Renderer renderer(mipcast::make_phantom({160, 160, 120}));
  std::vector<uint16_t> front(256 * 256), side(256 * 256);
  auto render = [&](double azimuth, std::vector<uint16_t>& out) {
    mipcast::ViewParams p;
    p.azimuth = azimuth;
    p.width = p.height = 256;
    mipcast::RenderControl c;
    c.threads = 1;
    renderer.render_into(renderer.view(p), out, c);
  };
  std::thread a(render, 0.0, std::ref(front)), b(render, 90.0, std::ref(side));
  a.join();
  b.join();
  std::atomic<bool> cancel{true};  // e.g. set by a newer request
  mipcast::RenderControl c;
  c.cancel = &cancel;
  try {
    renderer.render(renderer.view({}), c);
  } catch (const mipcast::CancelledError& e) {
    std::cout << "cancelled: " << e.what() << "\n";
  }
  std::cout << "front and side rendered concurrently; centre pixels " << front[128 * 256 + 128] << " and "
            << side[128 * 256 + 128] << "\n";
  return 0;
}
