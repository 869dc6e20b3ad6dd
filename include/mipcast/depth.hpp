#pragma once
// The depth of a projection: where along each ray lies the sample that gave the pixel (docs/geometry.md, "Depth"),
// for picking and for depth-coloured displays.
#include <vector>

#include "mipcast/export.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/volume.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// Per pixel (row-major), the distance in mm from the viewer of the sample that gave the pixel: for MIP the first
/// sample, front to back, whose value is the pixel's maximum; for MinIP, its minimum. NaN where the pixel has no
/// sample.
struct DepthImage {
  int width = 0, height = 0;
  std::vector<float> mm;
};

/// The distance from the viewer of the point at continuous voxel index `idx` (x, y, z): along the view direction
/// from the plane that touches the volume's bounding sphere on the camera's side (parallel views), or from the eye
/// less the eye's distance to that sphere (perspective views). In double precision.
double viewer_distance(const ViewSetup& view, const double* idx);

/// The definition transcribed: each ray's samples in order. Throws Error naming "mode" for a mode other than MIP
/// and MinIP (an average has no sample of its own).
DepthImage render_depth_reference(const Volume& vol, const ViewSetup& view);

MIPCAST_API_END
}  // namespace mipcast
