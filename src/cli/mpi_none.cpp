// --mpi in a build without MPI: refused before anything runs (cli.cpp checks mpi_built()).
#include "mipcast/error.hpp"
#include "mpi.hpp"

namespace mipcast::cli {

namespace {
[[noreturn]] void no_mpi() { throw Error("--mpi: this mipcast was built without MPI"); }
}  // namespace

bool mpi_built() { return false; }
MpiSession::MpiSession() { no_mpi(); }
MpiSession::~MpiSession() = default;
bool MpiSession::root() const { return true; }
void MpiSession::fail(const std::string&) {}
std::unique_ptr<Scene> open_distributed_scene(const InputOptions&, const RendererOptions&,
                                              const std::function<void(const VolumeInfo&)>&, double&, bool) {
  no_mpi();
}
int cmd_bench_mpi(const InputOptions&, const RenderOptions&, int, const std::string&) { no_mpi(); }

}  // namespace mipcast::cli
