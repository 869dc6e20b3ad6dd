// mipcast --mpi under mpirun: the distributed images equal one process's bit for bit (every mode, slab, crop and
// camera, 2 and 3 ranks, phantom, files and a real CT), and a failure on one rank stops every rank with one error.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <random>
#include <sstream>

#include "cli_util.hpp"
#include "sample_files.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace mipcast;
using mipcast::test::error_lines;
using mipcast::test::run;
using mipcast::test::RunResult;
using mipcast::test::slurp;

namespace {

#ifdef MIPCAST_MPIRUN
// `args` on `np` ranks of this machine (more ranks than cores is allowed; as root Open MPI needs to be told);
// a run that hangs is killed after 120 s (status 124). Under AddressSanitizer the ranks do not check for leaks:
// Open MPI unloads its components before the check, so their allocations cannot be told from mipcast's (the
// tests without MPI check mipcast's).
RunResult mpirun(int np, const std::string& args, const fs::path& dir) {
  std::string prefix = "ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 timeout 120 " + std::string(MIPCAST_MPIRUN) +
                       " --oversubscribe -np " + std::to_string(np) + " ";
  if (geteuid() == 0) prefix += "--allow-run-as-root ";
  return run(args + " --mpi", dir, prefix);
}

// Random view options: camera, mode, slab, crop, perspective (within dims).
std::string random_view(std::mt19937& rng, const std::array<int64_t, 3>& dims) {
  std::uniform_real_distribution<double> az(0, 360), el(-90, 90), u(0, 1);
  static const char* modes[] = {"mip", "minip", "aip"};
  std::ostringstream o;
  o << " --azimuth " << az(rng) << " --elevation " << (u(rng) < 0.2 ? 0.0 : el(rng)) << " --mode "
    << modes[std::uniform_int_distribution<int>(0, 2)(rng)] << " --size " << int(20 + 60 * u(rng)) << "x"
    << int(20 + 60 * u(rng));
  if (u(rng) < 0.4) o << " --slab " << 5 + 40 * u(rng) << " --slab-offset " << (u(rng) - 0.5) * 20;
  if (u(rng) < 0.4) {
    o << " --crop ";
    for (int a = 0; a < 3; ++a) {
      std::uniform_int_distribution<int64_t> idx(0, dims[a] - 1);
      const int64_t x = idx(rng), y = idx(rng);
      o << (a ? "," : "") << std::min(x, y) << "," << std::max(x, y);
    }
  }
  if (u(rng) < 0.25) o << " --perspective " << 20 + 40 * u(rng);
  return o.str();
}

// Renders `view` of `input` on np ranks and in one process; expects the same PNG and .npy bytes.
void expect_same_render(const std::string& input, const std::string& view, int np, const fs::path& dir) {
  const fs::path a = dir / "mpi.png", av = dir / "mpi.npy", b = dir / "one.png", bv = dir / "one.npy";
  fs::remove(a), fs::remove(av);
  const RunResult one = run("render " + input + view + " -q -o " + b.string() + " --values " + bv.string(), dir);
  ASSERT_EQ(one.status, 0) << view << "\n" << one.err;
  const RunResult r = mpirun(np, "render " + input + view + " -q -o " + a.string() + " --values " + av.string(), dir);
  ASSERT_EQ(r.status, 0) << np << " ranks:" << view << "\n" << r.err;
  EXPECT_EQ(slurp(av), slurp(bv)) << np << " ranks:" << view;
  EXPECT_EQ(slurp(a), slurp(b)) << np << " ranks:" << view;
}
#endif

}  // namespace

#ifdef MIPCAST_MPIRUN

TEST(Mpi, RenderMatchesOneProcessOnRandomViews) {
  const fs::path dir = test::temp_dir("mpi_views");
  const std::string input = "phantom:70x64x58 --spacing 0.9,1.1,1.3 --block 8";
  std::mt19937 rng(2026);
  for (int np : {2, 3})
    for (int i = 0; i < 8; ++i) expect_same_render(input, random_view(rng, {70, 64, 58}), np, dir);
  fs::remove_all(dir);
}

namespace {
// The float32 values of a .npy file written by --values (version 1 header).
std::vector<float> npy_floats(const fs::path& f) {
  const std::string b = slurp(f);
  if (b.size() < 10) return {};
  const size_t header = 10 + size_t(uint8_t(b[8])) + 256 * size_t(uint8_t(b[9]));
  std::vector<float> out((b.size() - header) / sizeof(float));
  std::memcpy(out.data(), b.data() + header, out.size() * sizeof(float));
  return out;
}
}  // namespace

// Volume rendering on 2 and 3 ranks: each rank's part with a block layer of its neighbours, the images composited in
// depth order on rank 0, within 1/255 of one process in every channel (rays end at opacity 255/256).
TEST(Mpi, VolumeRenderingWithinOneStepOfOneProcess) {
  const fs::path dir = test::temp_dir("mpi_vrt");
  const std::string input = "phantom:70x64x58 --spacing 0.9,1.1,1.3 --block 8";
  std::mt19937 rng(2812);
  std::uniform_real_distribution<double> u(0, 1);
  static const char* tfs[] = {"ct-bone", "ct-angio", "ct-soft"};
  float worst = 0;
  for (int np : {2, 3})
    for (int i = 0; i < 4; ++i) {
      std::ostringstream view;
      view << " --mode vrt --tf " << tfs[rng() % 3] << " --azimuth " << 360 * u(rng) << " --elevation "
           << -80 + 160 * u(rng) << " --size 64x56";
      if (u(rng) < 0.3) view << " --shading off";
      if (u(rng) < 0.3) view << " --perspective " << 20 + 40 * u(rng);
      if (u(rng) < 0.3) view << " --sampling trilinear";
      const fs::path a = dir / "mpi.npy", b = dir / "one.npy";
      fs::remove(a);
      const std::string args = "render " + input + view.str() + " -q -o " + (dir / "x.png").string() + " --values ";
      ASSERT_EQ(run(args + b.string(), dir).status, 0) << view.str();
      const RunResult r = mpirun(np, args + a.string(), dir);
      ASSERT_EQ(r.status, 0) << np << " ranks:" << view.str() << "\n" << r.err;
      const std::vector<float> x = npy_floats(a), y = npy_floats(b);
      ASSERT_EQ(x.size(), size_t(64 * 56 * 4)) << view.str();
      ASSERT_EQ(x.size(), y.size());
      float most = 0;
      for (size_t j = 0; j < x.size(); ++j) most = std::max(most, std::fabs(x[j] - y[j]));
      EXPECT_LE(most, 1.0f / 255) << np << " ranks:" << view.str();
      worst = std::max(worst, most);
    }
  std::cout << "largest difference from one process: " << worst * 255 << " / 255\n";
  fs::remove_all(dir);
}

TEST(Mpi, FilesSplitAlongTheirSliceAxis) {
  const fs::path dir = test::temp_dir("mpi_files");
  // A NRRD written by export (read whole, then cropped), and a MetaImage whose slices run along x (read in part).
  ASSERT_EQ(run("export phantom:40x36x50 -o " + (dir / "v.nrrd").string(), dir).status, 0);
  expect_same_render((dir / "v.nrrd").string() + " --block 8", " --azimuth 33 --elevation 21 --mode aip", 2, dir);
  auto img = test::make_float_itk(30, 20, 40, [](int x, int y, int z) { return float((x * 7 + y * 3 + z * 5) % 200); });
  test::ImageF::DirectionType d;  // file axes 0, 1, 2 along canonical y, z, x
  d.Fill(0);
  d[1][0] = d[2][1] = d[0][2] = 1;
  img->SetDirection(d);
  test::write_itk(img, (dir / "v.mha").string(), false);
  expect_same_render((dir / "v.mha").string() + " --block 8", " --azimuth 120 --elevation -35", 3, dir);
  fs::remove_all(dir);
}

TEST(Mpi, RealCtMatchesOneProcess) {
  const std::string ds = test::datasets_dir();
  if (ds.empty()) GTEST_SKIP() << "no datasets";
  const std::string ct = ds + "/lidc-idri-0001-ct-contrast/dicom";
  if (!fs::is_directory(ct)) GTEST_SKIP() << "no " << ct;
  const fs::path dir = test::temp_dir("mpi_ct");
  expect_same_render(ct, " --azimuth 30 --elevation 25 --size 256x256 --slab 60", 2, dir);
  expect_same_render(ct, " --azimuth 200 --elevation -50 --size 200x240 --mode aip --crop 100,400,80,420,10,120", 3,
                     dir);
  fs::remove_all(dir);
}

TEST(Mpi, RotateWritesTheSameFrames) {
  const fs::path dir = test::temp_dir("mpi_rotate");
  const std::string args = "rotate phantom:60 --frames 4 --elevation 30 --size 48x40 -q -o ";
  ASSERT_EQ(run(args + (dir / "one").string(), dir).status, 0);
  const RunResult r = mpirun(2, args + (dir / "mpi").string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  for (int i = 0; i < 4; ++i) {
    const std::string f = "frame_000" + std::to_string(i) + ".png";
    ASSERT_TRUE(fs::exists(dir / "mpi" / f)) << f;
    EXPECT_EQ(slurp(dir / "mpi" / f), slurp(dir / "one" / f)) << f;
  }
  fs::remove_all(dir);
}

TEST(Mpi, BenchReportsTheSlowestRankTheReductionAndTheFrame) {
  const fs::path dir = test::temp_dir("mpi_bench");
  const RunResult r = mpirun(2, "bench phantom:64 --frames 4 --size 64x64 -q --json " + (dir / "b.json").string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* s : {"2 ranks", "slowest rank render", "reduction", "composed frame", "8192 bytes"})
    EXPECT_NE(r.out.find(s), std::string::npos) << s << "\n" << r.out;
  const std::string js = slurp(dir / "b.json");
  for (const char* k : {"\"ranks\": 2", "\"render_ms\"", "\"reduce_ms\"", "\"frame_ms\"", "\"bytes_per_frame\": 8192"})
    EXPECT_NE(js.find(k), std::string::npos) << k << "\n" << js;
  fs::remove_all(dir);
}

TEST(Mpi, ARankThatCannotReadItsPartStopsEveryRank) {
  const fs::path dir = test::temp_dir("mpi_fail");
  // A NIfTI file cut short: the first rank's slices are there, the last rank's are not, and only it finds out.
  const fs::path nii = dir / "cut.nii";
  test::write_itk(test::make_itk(20, 16, 40, {1, 1, 1}), nii.string(), false);
  fs::resize_file(nii, fs::file_size(nii) - 20 * 16 * 2 * 10);
  const std::string out = " --block 8 -o " + (dir / "o.png").string();
  const auto t0 = std::chrono::steady_clock::now();
  const RunResult r = mpirun(2, "render " + nii.string() + out, dir);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 60);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.status, 124) << "hung";
  EXPECT_EQ(error_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("mipcast: error: rank 1: " + nii.string()), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "o.png"));
  // One process fails on the same file.
  const RunResult one = run("render " + nii.string() + out, dir);
  EXPECT_NE(one.status, 0);
  EXPECT_NE(one.err.find(nii.string()), std::string::npos) << one.err;
  fs::remove_all(dir);
}

TEST(Mpi, BadRequestsGiveOneErrorOnEveryRank) {
  const fs::path dir = test::temp_dir("mpi_bad");
  const std::string out = " -o " + (dir / "o.png").string();
  struct Case {
    int np;
    std::string args, expect;
  };
  const Case cases[] = {
      {3, "render phantom:40 --block 32" + out, "--mpi: 3 ranks, but the volume has only 2 block layers"},
      {2, "render phantom:40 --block 8 --crop 0,50,0,5,0,5" + out, "--crop"},
      {2, "render phantom:40 --block 8 --engine simple" + out, "--engine: --mpi needs a bricked level"},
      {2, "render " + (dir / "missing.nii").string() + out, "missing.nii: no such file"},
      {2, "bench phantom:40 --modes mip,aip", "--modes"},
      {2, "bench phantom:40 --block 8 --mode vrt", "--mode vrt"},
  };
  for (const Case& c : cases) {
    const RunResult r = mpirun(c.np, c.args, dir);
    EXPECT_EQ(r.status == 0, false) << c.args;
    EXPECT_NE(r.status, 124) << "hung: " << c.args;
    EXPECT_EQ(error_lines(r.err), 1) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << "\n" << r.err;
  }
  EXPECT_FALSE(fs::exists(dir / "o.png"));
  fs::remove_all(dir);
}

TEST(Mpi, OneRankWithoutMpirunIsOneProcess) {
  const fs::path dir = test::temp_dir("mpi_single");
  const RunResult one = run("render phantom:48 --azimuth 10 --elevation 60 -q --values " + (dir / "a.npy").string() +
                                " -o " + (dir / "a.png").string(),
                            dir);
  ASSERT_EQ(one.status, 0) << one.err;
  const RunResult r = run("render phantom:48 --azimuth 10 --elevation 60 -q --mpi --values " +
                              (dir / "b.npy").string() + " -o " + (dir / "b.png").string(),
                          dir,
                          std::string("ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 ") +
                              (geteuid() == 0 ? "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 " : ""));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(slurp(dir / "a.npy"), slurp(dir / "b.npy"));
  fs::remove_all(dir);
}

#else

TEST(Mpi, RefusedWithoutMpi) {
  const fs::path dir = test::temp_dir("mpi_none");
  const RunResult r = run("render phantom:16 --mpi -o " + (dir / "o.png").string(), dir);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--mpi: this mipcast was built without MPI"), std::string::npos) << r.err;
  fs::remove_all(dir);
}

#endif
