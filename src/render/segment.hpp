#pragma once
// Internal: one ray through one block, the unit of work of the sampling kernels.
#include <cstddef>
#include <cstdint>
#include <string>

namespace mipcast {

/// Brings the next block into cache a little at a time while the current block is cast (the kernels visit
/// a block's cache lines in an order the hardware prefetcher cannot follow). Spreading the requests over
/// the work matters: a burst of them fills the core's miss buffers and stalls it.
class Prefetcher {
 public:
  void start(const uint16_t* block, size_t elems) {
    p_ = reinterpret_cast<const char*>(block);
    end_ = p_ + elems * sizeof(uint16_t);
  }
  size_t remaining() const { return size_t(end_ - p_) / 64; }
  void step(size_t lines) {
    for (; lines > 0 && p_ < end_; --lines, p_ += 64) __builtin_prefetch(p_, 0, 2);
  }
  void finish() { step(remaining()); }

 private:
  const char* p_ = nullptr;
  const char* end_ = nullptr;
};

/// Samples j = 0 .. count-1 lie on block-local plane k0 + j at the local fixed-point in-plane positions
/// p0[s] + j * d[s] (kFracBits fractional bits, always within the block's stored voxels).
struct Segment {
  const uint16_t* block;
  int64_t p0[2];
  int64_t d[2];
  int32_t k0, count;
  int32_t su, sv, sm;  // element strides of the in-plane axes and of the plane axis
};

/// The rows of one image column through one block, for views whose image columns run along z with a
/// fixed in-plane u (rotations about z, elevation 0): on plane k every row samples the same two z lines
/// (u = iu and iu + 1) with one u weight, and row r always samples z index iv[r] with weight wv[r].
struct ColumnJob {
  const uint16_t* block;
  int32_t su, sm;     // element strides of the u axis and of the plane axis (z lines have stride 1)
  int64_t pu, du;     // local fixed-point u position on the first plane, and its step per plane
  int32_t k0, count;  // first local plane and number of planes
  int32_t rows;
  const int32_t* iv;               // per row: local z index (iv + 1 is the other neighbour)
  const float* wv;                 // per row: z weight
  uint16_t* pixels;                // per row: the pixel's value in, max(value, samples) out
  uint16_t skip_max;               // rows whose value is >= skip_max cannot change (65535: no skipping)
  Prefetcher* prefetch = nullptr;  // the next block's lines: about prefetch_lines of them, spread over the job
  int32_t prefetch_lines = 0;
};

/// The max sample of a segment (0 if count == 0): plain scalar loop.
uint16_t cast_scalar(const Segment& s);
/// The same with the SIMD kernel of the dispatched target.
uint16_t cast_simd(const Segment& s);
/// Column jobs: scalar loop and SIMD kernel (SIMD across rows, contiguous z loads and lane permutes).
void cast_column_scalar(const ColumnJob& j);
void cast_column_simd(const ColumnJob& j);
/// The target cast_simd runs on.
std::string simd_target_name();

}  // namespace mipcast
