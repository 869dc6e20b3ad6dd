#pragma once
// The commands: one parsed command line, checked and run.
#include <functional>
#include <memory>
#include <string>

#include "open.hpp"

namespace mipcast::cli {

/// One parsed command line.
struct Invocation {
  std::string command;  // info, render, rotate, bench, demo, compare, export, serve
  InputOptions in;
  RenderOptions r;
  int frames = 36;
  int repeats = 5;     // bench: repetitions of the thread-scaling measurement
  int fps = 12;        // rotate: frames per second of a movie
  bool quiet = false;  // --quiet: no progress, no chatter on stderr
  std::string dir;     // rotate: output directory or movie file; demo: output directory
  std::string json, block_sizes, csv;
  std::string modes;                    // bench --modes: projection variants compared frame by frame
  std::string elevations;               // bench --elevations: rotations at several elevations, frame by frame
  int port = 8080;                      // serve
  int ws_port = 0;                      // serve
  std::string bind = "127.0.0.1";       // serve
  bool mpi = false;                     // render, rotate, bench: every MPI rank renders its part (docs/distributed.md)
  std::string against = "trilinear:4";  // compare: the sampling compared with cell-border sampling
  int truth_oversample = 16;            // compare: oversampling of the high-accuracy truth
};

/// Loads `in` (with `mpi`, this rank's part only) and bricks it; `check` is called with the whole volume's
/// description before bricking, to refuse a view before the work. Sets `load_s` to the loading time. `vrt`: the
/// scene renders volume rendering (with `mpi`, each rank's part then holds a block layer of its neighbours).
std::unique_ptr<Scene> open_scene(const InputOptions& in, const RendererOptions& o, bool mpi,
                                  const std::function<void(const VolumeInfo&)>& check, double& load_s,
                                  bool vrt = false);

/// Checks every option value of `inv` without touching any file; throws Error naming the option.
void check_options(const Invocation& inv);
/// check_options, then runs the command. Returns the exit code; throws Error.
int run_command(Invocation& inv);

int cmd_info(const InputOptions& in);
/// mipcast tf [NAME] [-o FILE]: the presets, or one as JSON.
int cmd_tf(const std::string& name, const std::string& output);
int cmd_render(const InputOptions& in, const RenderOptions& r, bool mpi = false);
int cmd_rotate(const InputOptions& in, const RenderOptions& r, int frames, const std::string& out, int fps,
               bool mpi = false);
int cmd_bench(const InputOptions& in, const RenderOptions& r, int frames, int repeats, const std::string& json,
              const std::string& block_sizes, const std::string& csv, const std::string& modes = "",
              const std::string& elevations = "");
int cmd_demo(const std::string& dir, int frames, const RenderOptions& engine);

int cmd_brick(const InputOptions& in, const RenderOptions& r);

}  // namespace mipcast::cli
