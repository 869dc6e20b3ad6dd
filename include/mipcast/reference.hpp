#pragma once
#include <functional>
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/image.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// The reference renderer (every mode, crop and slab): a plain single-threaded implementation of
/// docs/geometry.md.
/// It defines the right image; every faster engine must reproduce it bit for bit.
Image render_reference(const Volume& vol, const ViewSetup& view);

/// A high-accuracy image for judging the samplings: the view's trilinear samples (its step; set a large
/// oversample, e.g. 16) with positions and interpolation in double precision and no rounding, reduced by the view's
/// mode in double. Raw units (a pixel with no sample is the volume's minimum, or maximum for MinIP). Slow: rows are
/// rendered on `threads` workers.
struct AccurateOptions {
  int threads = 0;  // 0: all cores; else 1..kMaxThreads (schedule.hpp)
  /// Called with the fraction of rows done (0..1), from one worker at a time.
  std::function<void(double)> progress;
};
std::vector<double> render_accurate(const Volume& vol, const ViewSetup& view, const AccurateOptions& opt = {});

MIPCAST_API_END
}  // namespace mipcast
