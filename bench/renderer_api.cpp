// Google Benchmark of a render through the C++ API: Renderer::view and Renderer::render of the 512x512x376
// phantom (0.7 x 0.7 x 1.0 mm) at 512x512, zoom 1, all cores (--threads=N: N). One iteration is one frame of a turn
// about z in 36 frames (azimuth 360 i / 36); one repetition is one turn (36 iterations), so each repetition's time is
// the mean time per frame over a turn (after one untimed turn). bench/python_overhead.py compares it with the same
// renders from Python.
#include <benchmark/benchmark.h>

#include <string>

#include "mipcast/renderer.hpp"

using namespace mipcast;

namespace {

constexpr int kFrames = 36;
int g_threads = 0;  // --threads=N (0: all cores)

ViewParams frame(int i) {
  ViewParams p;
  p.azimuth = 360.0 * (i % kFrames) / kFrames;
  p.width = p.height = 512;
  p.zoom = 1.0;
  return p;
}

/// The renderer, after one untimed turn (as bench/python_overhead.py warms up its own).
const Renderer& phantom_renderer() {
  static const Renderer r = [] {
    Renderer w(make_phantom({512, 512, 376}, {0.7, 0.7, 1.0}),
               RendererOptions(EngineLevel::Parallel, kDefaultBlock, g_threads));
    for (int i = 0; i < kFrames; ++i) w.render(w.view(frame(i)));
    return w;
  }();
  return r;
}

void render_turn(benchmark::State& state) {
  const Renderer& r = phantom_renderer();
  int i = 0;
  for (auto _ : state) {
    const RenderResult res = r.render(r.view(frame(i++)));
    benchmark::DoNotOptimize(res.image.raw.data());
  }
  state.SetLabel(std::to_string(r.threads()) + " threads, SIMD " + r.simd_target());
}

}  // namespace

BENCHMARK(render_turn)
    ->Name("render/phantom-512x512x376/512x512")
    ->Iterations(kFrames)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

int main(int argc, char** argv) {
  // Our one option, --threads=N, is taken out before Google Benchmark reads the rest.
  int n = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--threads=", 0) == 0)
      g_threads = std::stoi(a.substr(10));
    else
      argv[n++] = argv[i];
  }
  argc = n;
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
