// The public renderer: a thin layer over the engine that owns its views.
#include "mipcast/renderer.hpp"

#include <chrono>

#include "mipcast/error.hpp"
#include "src/render/engine.hpp"

namespace mipcast {

struct Renderer::Impl {
  Engine engine;
  template <class V>
  Impl(V&& v, const RendererOptions& o) : engine(std::forward<V>(v), o) {}
};

Renderer::Renderer(Volume&& vol, const RendererOptions& opt) : impl_(std::make_unique<Impl>(std::move(vol), opt)) {}
Renderer::Renderer(const Volume& vol, const RendererOptions& opt) : impl_(std::make_unique<Impl>(vol, opt)) {}
Renderer::Renderer(const VolumeBuffer& buf, const RendererOptions& opt) : impl_(std::make_unique<Impl>(buf, opt)) {}
Renderer::~Renderer() = default;
Renderer::Renderer(Renderer&&) noexcept = default;
Renderer& Renderer::operator=(Renderer&&) noexcept = default;

const VolumeInfo& Renderer::info() const { return impl_->engine.info(); }

View Renderer::view(const ViewParams& p) const {
  View v;
  v.params_ = p;
  v.setup_ = make_view(info().dims, info().spacing, p);
  v.owner_ = impl_.get();
  return v;
}

RenderStats Renderer::render_into(const View& v, std::span<uint16_t> out, const RenderControl& c) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  const size_t n = size_t(v.width()) * size_t(v.height());
  if (out.size() < n)
    throw Error("output buffer",
                "holds " + std::to_string(out.size()) + " values, the view needs " + std::to_string(n));
  const auto t0 = std::chrono::steady_clock::now();
  RenderCounters counters;
  impl_->engine.render_into(v.setup(), c.threads, out.data(), &counters, c.cancel);
  RenderStats s;
  s.samples = counters.samples;
  s.blocks_cast = counters.blocks_cast;
  s.blocks_skipped = counters.blocks_skipped;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return s;
}

RenderResult Renderer::render(const View& v, const RenderControl& c) const {
  if (v.owner_ != impl_.get()) throw Error("view", "made by another renderer");
  RenderResult r;
  r.image.width = v.width();
  r.image.height = v.height();
  r.image.type = info().type;
  r.image.map = info().map;
  r.image.raw.resize(size_t(v.width()) * size_t(v.height()));
  r.stats = render_into(v, r.image.raw, c);
  return r;
}

const Schedule& Renderer::schedule() const { return impl_->engine.schedule(); }
int Renderer::threads() const { return impl_->engine.threads(); }
std::string Renderer::simd_target() const { return simd_target_name(impl_->engine.target()); }
double Renderer::bricking_seconds() const { return impl_->engine.bricking_seconds(); }

}  // namespace mipcast
