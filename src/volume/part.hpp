#pragma once
// Internal: building some planes of a volume only (load_volume with LoadOptions::part).
#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>

#include "mipcast/convert.hpp"
#include "mipcast/export.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// slices_to_volume, for a whole volume or (`part` true) for some slices of one. A part accepts only the values
/// that the whole's conversion stores the same whatever its range: integers that fit 16 bits, as int16 when T is
/// signed and uint16 otherwise; anything else throws Error("volume: loading a part needs ...").
/// With `threads` > 1 the slices are read and placed on that many threads at once (std::thread): `slice` is then
/// called concurrently, each call with a scratch of its own; the result is the same.
/// `progress` (when not empty) is told the fraction of the slices read in the first pass, one call at a time.
template <class T>
void convert_slices(const SliceSource<T>& slice, const std::array<int64_t, 3>& dims,
                    const std::array<double, 3>& spacing, LoadInfo& info, Volume& out, size_t memory_limit, bool part,
                    int threads = 1, const std::function<void(double)>& progress = {});

/// Planes planes[0] .. planes[1] (inclusive, along z) of make_phantom(dims, spacing), without the others.
Volume make_phantom(const std::array<int64_t, 3>& dims, const std::array<double, 3>& spacing,
                    const std::array<int64_t, 2>& planes, size_t memory_limit);

MIPCAST_INTERNAL_END
}  // namespace mipcast
