#pragma once
// --mpi: every MPI rank loads and bricks its part of the volume, renders it, and the partial images are reduced
// onto rank 0 (docs/distributed.md). Without MPI at build time the functions refuse with a clear error.
#include <functional>
#include <memory>
#include <string>

#include "open.hpp"

namespace mipcast::cli {

/// Whether this build has MPI.
bool mpi_built();

/// MPI for one command: initialised by the constructor and finalised by the destructor.
class MpiSession {
 public:
  MpiSession();
  ~MpiSession();
  MpiSession(const MpiSession&) = delete;
  MpiSession& operator=(const MpiSession&) = delete;
  bool root() const;
  /// After this rank's command failed with `message`: when the rank has not yet met the others, it brings the
  /// error to their first meeting point, so that they stop too.
  void fail(const std::string& message);
};

/// The scene of this rank's part (open_scene with --mpi); every rank must call it. `vrt`: a volume rendering scene,
/// whose parts hold a block layer of their neighbours for the gradients and are composited in depth order.
std::unique_ptr<Scene> open_distributed_scene(const InputOptions& in, const RendererOptions& o,
                                              const std::function<void(const VolumeInfo&)>& check, double& load_s,
                                              bool vrt);
/// bench --mpi: a rotation about z, per frame the slowest rank's render, the reduction and the composed frame.
int cmd_bench_mpi(const InputOptions& in, const RenderOptions& r, int frames, const std::string& json);

/// Thrown on the ranks other than 0 when rank 0 reports an error: they exit with status 1 and print nothing.
struct RankStopped {};

}  // namespace mipcast::cli
