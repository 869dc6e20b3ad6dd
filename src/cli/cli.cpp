#include "cli.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cstring>
#include <exception>
#include <iostream>

#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/vrt.hpp"
#include "mipcast/window.hpp"
#include "mpi.hpp"
#include "options.hpp"
#include "progress.hpp"

namespace mipcast::cli {

namespace {

void add_quiet(CLI::App* app, bool& quiet) {
  app->add_flag("-q,--quiet", quiet,
                "No progress and no messages on stderr but errors and data warnings (results on stdout stay)");
}

void add_mpi(CLI::App* app, bool& mpi) {
  app->add_flag("--mpi", mpi,
                "Under mpirun: each rank loads, bricks and renders its part of the volume; rank 0 composes the "
                "image and writes the outputs (docs/distributed.md)");
}

void add_input(CLI::App* app, InputOptions& in) {
  app->add_option("input", in.inputs,
                  "Volume: DICOM directory, .nii/.nii.gz, .nrrd/.nhdr, .mha/.mhd, raw file(s) or directory, or "
                  "phantom:N / phantom:NXxNYxNZ")
      ->required();
  app->add_option("--raw-dims", in.raw_dims, "Raw input dims X,Y,Z");
  app->add_option("--raw-type", in.raw_type,
                  "Raw voxel type: u8, i8, u16le, u16be, i16le, i16be, u32le, ..., f32le, f64be");
  app->add_option("--spacing", in.spacing, "Voxel spacing SX,SY,SZ in mm (required for raw, overrides files)");
  app->add_option("--series", in.series, "DICOM SeriesInstanceUID to read from a directory of several series");
  app->add_option("--memory-limit", in.memory_limit,
                  "Memory budget in MiB: bricks larger than it render out of core from a brick file in $TMPDIR, "
                  "keeping about half of it resident (default: the memory available)");
}

void add_engine(CLI::App* app, RenderOptions& r) {
  app->add_option("--engine", r.engine, "Engine level: simple, blocked, superscalar, skipping, parallel (default)");
  app->add_option("--block", r.block, "Block edge in voxels (default 48)");
  app->add_option("--threads", r.threads, "Worker threads for the parallel level (default: all cores)");
  app->add_option("--simd", r.simd, "Force a SIMD target, e.g. AVX3, AVX2, SSE4 (default: the best available)");
  app->add_option("--path", r.path,
                  "Engine path: auto (default) or column, tilted, steep, planar, rays, tri-column, trilinear "
                  "(docs/architecture.md); a path that cannot serve a view is an error");
}

void add_view(CLI::App* app, RenderOptions& r, bool with_azimuth, bool with_sampling = true) {
  if (with_azimuth) app->add_option("--azimuth", r.azimuth, "Azimuth in degrees (rotation about z)");
  app->add_option("--elevation", r.elevation, "Elevation in degrees (-90: axial view from the feet)");
  app->add_option("--size", r.size, "Image size WxH (default: the largest volume dimension, square)");
  auto* zoom = app->add_option("--zoom", r.zoom,
                               "Zoom factor (1: the volume's diagonal fills the image), or 'fit': the volume's "
                               "projection for this view fills it (default: fit for render, 1 for rotate)");
  app->add_option("--pixel-size", r.pixel_size, "Pixel size in mm (instead of --zoom)")->excludes(zoom);
  auto* window = app->add_option("--window", r.window,
                                 "Display window CENTER,WIDTH in physical units (default: from the image's values, "
                                 "no-sample and padding pixels left out)");
  app->add_option("--preset", r.preset, "Display window preset in HU: " + window_preset_names())->excludes(window);
  app->add_option("--mode", r.mode,
                  "mip (default), minip (minimum), aip (average), vrt (volume rendering, docs/vrt.md), dmip "
                  "(depth-shaded MIP), lmip (local MIP: the first local maximum above --threshold), mida (maximum "
                  "intensity difference accumulation); docs/geometry.md");
  app->add_option("--tf", r.tf,
                  "vrt, mida: transfer function, a preset (" + transfer_function_list() +
                      ") or a .json file (default for vrt: ct-bone for CT, else mr-default; for mida: grey from the "
                      "window)");
  app->add_option("--depth-cue", r.depth_cue,
                  "dmip: how much the farthest samples are dimmed, 0..1 (default 0.5: to half their value)");
  app->add_option("--threshold", r.threshold,
                  "lmip: the value (HU for CT) a local maximum must reach (default 150 for CT, else the middle of "
                  "the volume's values)");
  app->add_option("--mida-gamma", r.mida_gamma, "mida: -1 (volume rendering) .. 0 (MIDA, the default) .. 1 (MIP)");
  app->add_option("--tf-shift", r.tf_shift, "vrt: move the transfer function along the value axis (HU for CT)");
  app->add_option("--tf-scale", r.tf_scale, "vrt: stretch the transfer function about its centre (default 1)");
  app->add_option("--shading", r.shading, "vrt: on (default) or off");
  app->add_option("--background", r.background, "vrt, mida: the colour behind the rays, R,G,B in 0..1 (default 0,0,0)");
  app->add_option("--slab", r.slab, "Thick slab: only samples within THICKNESS/2 mm of the centre plane count");
  app->add_option("--slab-offset", r.slab_offset, "Slab centre plane: mm from the volume centre along the view");
  app->add_option("--crop", r.crop, "Crop box X0,X1,Y0,Y1,Z0,Z1 in voxel indices (inclusive): only samples inside");
  app->add_option("--perspective", r.perspective, "Perspective camera with this field of view in degrees");
  app->add_option("--distance", r.distance,
                  "Perspective: eye distance from the volume centre in mm (default: the volume fills the view)");
  if (with_sampling) {
    app->add_option("--sampling", r.sampling,
                    "cell (default: on the voxel planes, bilinear) or trilinear (equidistant steps, docs/geometry.md)");
    app->add_option("--oversample", r.oversample,
                    "Trilinear sampling: samples per smallest voxel spacing, 1..64 (default 1)");
  }
  add_engine(app, r);
}

}  // namespace

int parse_command_line(int argc, const char* const* argv, Invocation& inv) {
  CLI::App app{"mipcast: fast, exact maximum intensity projections of CT and MR volumes on the CPU"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "mipcast 0.1.0");

  auto* info = app.add_subcommand("info", "Describe a volume: dims, spacing, type, values, orientation, warnings");
  add_input(info, inv.in);

  auto* render = app.add_subcommand("render", "Render one MIP view to PNG (and exact values to .npy or .nrrd)");
  add_input(render, inv.in);
  add_view(render, inv.r, true);
  render->add_option("-o,--output", inv.r.output, "Output PNG (8-bit display image)")->required();
  render->add_option("--values", inv.r.values, "Also write the exact pixel values: OUT.npy or OUT.nrrd");
  render->add_option("--depth", inv.r.depth,
                     "mip, minip, dmip, lmip, mida: also write the distance in mm from the viewer of each pixel's "
                     "sample (mida: where its opacity reaches 1/2), float32 OUT.npy (NaN: none; docs/geometry.md)");
  add_mpi(render, inv.mpi);

  auto* rotate =
      app.add_subcommand("rotate", "Render a full turn about the z axis as a movie or a directory of numbered PNGs");
  add_input(rotate, inv.in);
  add_view(rotate, inv.r, false);
  rotate->add_option("--frames", inv.frames, "Number of frames (default 36)");
  rotate->add_option("--fps", inv.fps, "Frames per second of a movie, 1..120 (default 12)");
  rotate
      ->add_option("-o,--output", inv.dir,
                   "Output: a movie (.mp4, .webm, .gif, .webp) or a directory of frame_NNNN.png (DIR or DIR/)")
      ->required();
  add_mpi(rotate, inv.mpi);

  auto* bench = app.add_subcommand("bench", "Time a rotation with every engine level, or a block-size sweep");
  add_input(bench, inv.in);
  add_view(bench, inv.r, false);
  bench->add_option("--frames", inv.frames, "Frames of the rotation (default 36)");
  bench->add_option("--repeats", inv.repeats, "Repetitions of the thread-scaling measurement (default 5)");
  bench->add_option("--json", inv.json, "Also write the results as JSON");
  bench->add_option("--block-sizes", inv.block_sizes, "Sweep block sizes, e.g. 16,24,32,48,64 (writes CSV)");
  bench->add_option("--modes", inv.modes,
                    "Compare projection variants frame by frame on one engine, e.g. "
                    "mip,minip,aip,mip+noskip,mip+slab=20 (instead of the level table)");
  bench->add_option("--elevations", inv.elevations,
                    "Compare rotations about z at these elevations frame by frame on one engine, e.g. "
                    "0,15,30,45,60,75,90 (instead of the level table)");
  bench->add_option("--csv", inv.csv, "CSV file of the block-size sweep (default block-sizes.csv)");
  add_mpi(bench, inv.mpi);

  auto* compare = app.add_subcommand(
      "compare",
      "Quality report: cell-border sampling against trilinear sampling and a high-accuracy truth (docs/quality.md)");
  add_input(compare, inv.in);
  add_view(compare, inv.r, true, false);
  compare->add_option("--against", inv.against, "The sampling to compare with: trilinear:N (default trilinear:4)");
  compare->add_option("--truth-oversample", inv.truth_oversample,
                      "Oversampling of the truth (trilinear in double precision), 1..64 (default 16)");
  compare->add_option("-o,--output", inv.r.output, "Output PNG: the report picture")->required();
  compare->add_option("--json", inv.json, "Also write the measurements as JSON");

  auto* exp = app.add_subcommand("export", "Write the volume, as mipcast reads it (canonical LPS, 16-bit), to NRRD");
  add_input(exp, inv.in);
  exp->add_option("-o,--output", inv.r.output, "Output .nrrd")->required();

  auto* brick = app.add_subcommand(
      "brick", "Brick the volume once and save it as a .mipc file that every command maps instead of loading");
  add_input(brick, inv.in);
  brick->add_option("--block", inv.r.block, "Block edge in voxels (default 48)");
  brick->add_option("-o,--output", inv.r.output, "Output .mipc")->required();

  auto* serve = app.add_subcommand(
      "serve", "Serve an interactive viewer of the volume to a browser (docs/viewer.md), on loopback by default");
  add_input(serve, inv.in);
  add_engine(serve, inv.r);
  serve->add_option("--port", inv.port, "TCP port (default 8080; 0: any free port, printed)");
  serve->add_option("--ws-port", inv.ws_port,
                    "TCP port of the WebSocket that carries the frames (default 0: any free port, printed)");
  serve->add_option("--bind", inv.bind,
                    "Address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 exposes the volume)");

  auto* tf = app.add_subcommand("tf", "List the volume rendering presets, or write one as the JSON file --tf reads");
  tf->add_option("name", inv.r.tf, "A preset (docs/vrt.md)");
  tf->add_option("-o,--output", inv.r.output, "Output .json (default: standard output)");

  auto* demo = app.add_subcommand("demo", "Rotate the built-in phantom into ./out and print the timing");
  demo->add_option("-o,--output", inv.dir, "Output directory (default ./out)");
  demo->add_option("--frames", inv.frames, "Number of frames (default 36)");
  add_engine(demo, inv.r);

  for (auto* sub : {info, render, rotate, bench, compare, exp, brick, serve, tf, demo}) add_quiet(sub, inv.quiet);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "mipcast: error: " << e.what() << " (see --help)\n";
    return 2;
  }
  for (auto* sub : {info, render, rotate, bench, compare, exp, brick, serve, tf, demo})
    if (*sub) inv.command = sub->get_name();
  if (inv.command == "demo" && inv.dir.empty()) inv.dir = "out";
  return -1;
}

namespace {

// --mpi: the command on every rank; rank 0 prints the one error line, every rank exits with status 1.
int run_mpi(Invocation& inv) {
  if (!mpi_built()) {
    std::cerr << "mipcast: error: --mpi: this mipcast was built without MPI (install Open MPI, libopenmpi-dev, and "
                 "rebuild)\n";
    return 1;
  }
  MpiSession session;
  set_quiet(inv.quiet || !session.root());
  if (!session.root()) {  // rank 0 says everything, the other ranks' errors included (docs/distributed.md)
    const int null = ::open("/dev/null", O_WRONLY);
    if (null >= 0) ::dup2(null, 2), ::close(null);
  }
  std::string msg;
  try {
    return run_command(inv);
  } catch (const RankStopped&) {
    return 1;
  } catch (const std::exception& e) {
    msg = error_message(e);
  }
  session.fail(msg);
  if (session.root()) std::cerr << "mipcast: error: " << msg << "\n";
  return 1;
}

}  // namespace

int run_cli(int argc, const char* const* argv) {
  install_output_cleanup();
  Invocation inv;
  const int rc = parse_command_line(argc, argv, inv);
  if (rc >= 0) return rc;
  if (inv.mpi) return run_mpi(inv);
  set_quiet(inv.quiet);
  try {
    return run_command(inv);
  } catch (const std::exception& e) {
    std::cerr << "mipcast: error: " << error_message(e) << "\n";
  }
  return 1;
}

}  // namespace mipcast::cli
