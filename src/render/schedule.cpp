// The schedule's ranges and the schedule a renderer's options resolve to.
#include "mipcast/schedule.hpp"

#include "mipcast/error.hpp"
#include "mipcast/renderer.hpp"
#include "src/render/segment.hpp"

namespace mipcast {

void check_block_edge(int block) {
  if (!valid_block_edge(block))
    throw Error("block", "block edge must be in " + std::to_string(kMinBlock) + ".." + std::to_string(kMaxBlock));
}

void check_threads(int threads) {
  if (threads < 0 || threads > kMaxThreads) throw Error("threads", "must be in 0.." + std::to_string(kMaxThreads));
}

void check_schedule(const Schedule& s) {
  check_threads(s.threads);
  if (s.bricked) check_block_edge(s.block);
  if (!s.bricked && s.path != Path::Auto)
    throw Error("path", std::string(path_name(s.path)) + " needs a bricked level (the reference level has no paths)");
}

Schedule resolve_schedule(const RendererOptions& opt) {
  Schedule s = opt.schedule ? *opt.schedule : schedule_of(opt.level, opt.block, opt.threads);
  if (opt.path != Path::Auto) s.path = opt.path;
  return s;
}

void check_renderer_options(const RendererOptions& opt) {
  check_threads(opt.threads);
  check_block_edge(opt.block);
  check_schedule(resolve_schedule(opt));
  simd_target_named(opt.simd_target);
}

}  // namespace mipcast
