#pragma once
#include "mipcast/geometry.hpp"
#include "mipcast/image.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {

/// The reference renderer (every mode, crop and slab): a plain single-threaded implementation of
/// docs/geometry.md.
/// It defines the right image; every faster engine must reproduce it bit for bit.
Image render_reference(const Volume& vol, const ViewSetup& view);

}  // namespace mipcast
