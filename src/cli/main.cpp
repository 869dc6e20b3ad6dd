// The mipcast command: info, render, rotate, demo.
#include <CLI/CLI.hpp>
#include <exception>
#include <iostream>

#include "commands.hpp"
#include "mipcast/error.hpp"

using namespace mipcast;
using namespace mipcast::cli;

namespace {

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
}

void add_engine(CLI::App* app, RenderOptions& r) {
  app->add_option("--engine", r.engine, "Engine level: simple, blocked, superscalar, skipping, parallel (default)");
  app->add_option("--block", r.block, "Block edge in voxels (default 48)");
  app->add_option("--threads", r.threads, "Worker threads for the parallel level (default: all cores)");
  app->add_option("--simd", r.simd, "Force a SIMD target, e.g. AVX3, AVX2, SSE4 (default: the best available)");
}

void add_view(CLI::App* app, RenderOptions& r, bool with_azimuth) {
  if (with_azimuth) app->add_option("--azimuth", r.azimuth, "Azimuth in degrees (rotation about z)");
  app->add_option("--elevation", r.elevation, "Elevation in degrees (-90: axial view from the feet)");
  app->add_option("--size", r.size, "Image size WxH (default: the largest volume dimension, square)");
  auto* zoom = app->add_option("--zoom", r.zoom, "Zoom factor (1: the volume's diagonal fills the image)");
  app->add_option("--pixel-size", r.pixel_size, "Pixel size in mm (instead of --zoom)")->excludes(zoom);
  app->add_option("--window", r.window, "Display window CENTER,WIDTH in physical units (default: the image's range)");
  add_engine(app, r);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"mipcast: fast, exact maximum intensity projections of CT and MR volumes on the CPU"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "mipcast 0.1.0");

  InputOptions in;
  RenderOptions r;
  int frames = 36;
  std::string dir;

  auto* info = app.add_subcommand("info", "Describe a volume: dims, spacing, type, values, orientation, warnings");
  add_input(info, in);

  auto* render = app.add_subcommand("render", "Render one MIP view to PNG (and exact values to .npy or .nrrd)");
  add_input(render, in);
  add_view(render, r, true);
  render->add_option("-o,--output", r.output, "Output PNG (8-bit display image)")->required();
  render->add_option("--values", r.values, "Also write the exact pixel values: OUT.npy or OUT.nrrd");

  auto* rotate = app.add_subcommand("rotate", "Render a full turn about the z axis as numbered PNGs");
  add_input(rotate, in);
  add_view(rotate, r, false);
  rotate->add_option("--frames", frames, "Number of frames (default 36)");
  rotate->add_option("-o,--output", dir, "Output directory")->required();

  std::string json, block_sizes, csv;
  auto* bench = app.add_subcommand("bench", "Time a rotation with every engine level, or a block-size sweep");
  add_input(bench, in);
  add_view(bench, r, false);
  bench->add_option("--frames", frames, "Frames of the rotation (default 36)");
  bench->add_option("--json", json, "Also write the results as JSON");
  bench->add_option("--block-sizes", block_sizes, "Sweep block sizes, e.g. 16,24,32,48,64 (writes CSV)");
  bench->add_option("--csv", csv, "CSV file of the block-size sweep (default block-sizes.csv)");

  auto* demo = app.add_subcommand("demo", "Rotate the built-in phantom into ./out and print the timing");
  std::string demo_dir = "out";
  demo->add_option("-o,--output", demo_dir, "Output directory (default ./out)");
  demo->add_option("--frames", frames, "Number of frames (default 36)");
  add_engine(demo, r);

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
  try {
    if (*info) return cmd_info(in);
    if (*render) return cmd_render(in, r);
    if (*rotate) return cmd_rotate(in, r, frames, dir);
    if (*bench) return cmd_bench(in, r, frames, json, block_sizes, csv);
    if (*demo) return cmd_demo(demo_dir, frames, r);
  } catch (const Error& e) {
    std::cerr << "mipcast: error: " << e.what() << "\n";
    return 1;
  } catch (const std::bad_alloc&) {
    std::cerr << "mipcast: error: out of memory\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "mipcast: error: " << e.what() << "\n";
    return 1;
  }
  return 1;
}
