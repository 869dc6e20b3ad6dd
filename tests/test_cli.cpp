// The mipcast command end to end: success paths and bad input (one-line error, non-zero exit, no output file).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli_util.hpp"
#include "mipcast/depth.hpp"
#include "mipcast/geometry.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/vrt.hpp"
#include "sample_files.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;

using mipcast::test::error_lines;
using mipcast::test::run;
using mipcast::test::RunResult;

namespace {

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = mipcast::test::temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
  }
  // Expects failure with one error line mentioning `needle`, and no file at `out`.
  void expect_failure(const std::string& args, const std::string& needle) {
    const fs::path out = dir / "out.png";
    const RunResult r = run(args + " -o " + out.string(), dir);
    EXPECT_NE(r.status, 0) << args;
    EXPECT_EQ(error_lines(r.err), 1) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(out)) << args;
    for (const auto& e : fs::directory_iterator(dir))
      EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << "temporary file left: " << e.path();
  }
  fs::path dir;
};

void write_bytes(const fs::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }

}  // namespace

TEST_F(Cli, RenderWritesPngAndValues) {
  const RunResult r = run("render phantom:32x24x20 --azimuth 30 --elevation 10 --size 40x30 -o " +
                              (dir / "a.png").string() + " --values " + (dir / "a.npy").string(),
                          dir);
  ASSERT_EQ(r.status, 0) << r.err;
  std::ifstream png(dir / "a.png", std::ios::binary);
  char sig[8];
  png.read(sig, 8);
  EXPECT_EQ(std::string(sig + 1, 3), "PNG");
  EXPECT_EQ(fs::file_size(dir / "a.npy"), 128u + 40 * 30 * 2);
}

TEST_F(Cli, RenderModesSlabsAndCropsMatchTheLibrary) {
  // The command's exact values against the reference renderer with the same view.
  const mipcast::Volume v = mipcast::make_phantom({40, 36, 30});
  struct Case {
    std::string args;
    mipcast::ViewParams p;
  };
  std::vector<Case> cases(5);
  for (auto& c : cases) {
    c.p.azimuth = 25;
    c.p.elevation = -15;
    c.p.width = 33;
    c.p.height = 29;
  }
  cases[0].args = "--mode minip --zoom 1.5";
  cases[0].p.mode = mipcast::Mode::MinIp;
  cases[0].p.zoom = 1.5;
  cases[1].args = "--mode aip --slab 12 --slab-offset -3 --zoom 1";
  cases[1].p.mode = mipcast::Mode::Aip;
  cases[1].p.slab = 12;
  cases[1].p.slab_offset = -3;
  cases[2].args = "--crop 3,30,0,35,10,25 --zoom 1";
  cases[2].p.crop = true;
  cases[2].p.crop_box.lo = {3, 0, 10};
  cases[2].p.crop_box.hi = {30, 35, 25};
  cases[3].args = "";  // render's default zoom: fit
  cases[3].p.zoom_fit = true;
  cases[4].args = "--perspective 35 --distance 80 --mode mip --slab 20";
  cases[4].p.perspective = 35;
  cases[4].p.distance = 80;
  cases[4].p.slab = 20;
  for (const Case& c : cases) {
    const fs::path npy = dir / "v.npy";
    const RunResult r = run("render phantom:40x36x30 --azimuth 25 --elevation -15 --size 33x29 " + c.args + " -o " +
                                (dir / "a.png").string() + " --values " + npy.string(),
                            dir);
    ASSERT_EQ(r.status, 0) << c.args << "\n" << r.err;
    std::ifstream in(npy, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), {});
    const mipcast::Image ref = mipcast::render_reference(v, mipcast::make_view(v.dims, v.spacing, c.p));
    ASSERT_EQ(bytes.size(), 128 + ref.raw.size() * 2) << c.args;
    for (size_t i = 0; i < ref.raw.size(); ++i) {
      int16_t got;
      std::memcpy(&got, bytes.data() + 128 + 2 * i, 2);
      ASSERT_EQ(got, int32_t(ref.raw[i]) - 32768) << c.args << " pixel " << i;
    }
  }
}

TEST_F(Cli, BadModeSlabAndCropOptions) {
  expect_failure("render phantom:16 --mode max", "--mode: unknown mode 'max'");
  expect_failure("render phantom:16 --slab -5", "--slab");
  expect_failure("render phantom:16 --slab-offset 4", "--slab-offset: needs a slab");
  expect_failure("render phantom:16 --crop 1,2,3", "--crop: expected X0,X1,Y0,Y1,Z0,Z1");
  expect_failure("render phantom:16 --crop 1,2,3,4,5,x", "--crop");
  expect_failure("render phantom:16 --crop 5,2,0,4,0,4", "--crop: X0 must not exceed X1");
  expect_failure("render phantom:16 --crop 0,15,0,16,0,4", "--crop: Y1 = 16 is outside the volume (indices 0..15)");
  expect_failure("render phantom:16 --crop 0,15,0,15,0,99", "--crop: Z1 = 99");
  expect_failure("render phantom:16 --zoom wide", "--zoom");
  expect_failure("render phantom:16 --perspective 200", "--perspective");
  expect_failure("render phantom:16 --distance 100", "--distance: needs a perspective camera");
  expect_failure("render phantom:16 --perspective 40 --zoom fit", "--zoom: 'fit' is not for a perspective camera");
}

// The library checks every rule, companions included; the command names its own options.
TEST_F(Cli, LibraryRulesNameTheOptions) {
  expect_failure("render phantom:16 --perspective 30 --pixel-size 1", "--pixel-size: not for a perspective camera");
  expect_failure("render phantom:16 --oversample 2", "--oversample: needs trilinear sampling");
  expect_failure("render phantom:16 --size 20000x10", "--size: width and height must be in 1..16384");
  expect_failure("render phantom:16 --block 3", "--block: block edge must be in 4..255");
  expect_failure("render phantom:16 --engine blocked --threads 2000", "--threads: must be in 0..1024");
  expect_failure("render phantom:16 --simd NO_SUCH", "--simd: 'NO_SUCH' is not available here");
  expect_failure("rotate phantom:16 --fps 0", "--fps: must be in 1..120");
}

TEST_F(Cli, InfoDescribesVolume) {
  const RunResult r = run("info phantom:20x22x24", dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("dims 20x22x24"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("int16"), std::string::npos);
}

TEST_F(Cli, RotateWritesFramesAndTiming) {
  const RunResult r = run("rotate phantom:24 --frames 4 --size 24x24 -o " + (dir / "movie").string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(fs::exists(dir / "movie" / ("frame_000" + std::to_string(i) + ".png")));
  EXPECT_NE(r.out.find("min"), std::string::npos);
  EXPECT_NE(r.out.find("avg"), std::string::npos);
}

TEST_F(Cli, BenchComparesVariantsAndElevations) {
  const fs::path js = dir / "v.json";
  const RunResult r = run(
      "bench phantom:40x36x30 --frames 3 --size 32x32 --modes mip,minip+slab=8,aip+noskip --json " + js.string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* row : {"\nmip ", "\nminip+slab=8 ", "\naip+noskip ", "median / first"})
    EXPECT_NE(r.out.find(row), std::string::npos) << row << " in " << r.out;
  EXPECT_EQ(r.out.find("superscalar"), std::string::npos) << "no level table: " << r.out;
  std::ifstream in(js);
  const std::string j((std::istreambuf_iterator<char>(in)), {});
  for (const char* key : {"\"variants\": [", "{\"variant\": \"minip+slab=8\", \"min_ms\": ", "\"median_ms\": "})
    EXPECT_NE(j.find(key), std::string::npos) << key << " in " << j;
  const RunResult e = run("bench phantom:40x36x30 --frames 3 --size 32x32 --elevations 0,30,90", dir);
  ASSERT_EQ(e.status, 0) << e.err;
  for (const char* row : {"\nelevation 0 ", "\nelevation 30 ", "\nelevation 90 "})
    EXPECT_NE(e.out.find(row), std::string::npos) << row << " in " << e.out;
}

TEST_F(Cli, BadBenchVariants) {
  const fs::path js = dir / "bad.json";
  for (const auto& [args, needle] : std::vector<std::pair<std::string, std::string>>{
           {"--modes mip,max", "--modes: unknown mode 'max'"},
           {"--modes mip+slab=0", "--modes: slab thickness"},
           {"--modes mip+fast", "--modes: unknown option 'fast'"},
           {"--elevations 0,95", "--elevations: each must be in -90..90"},
           {"--block-sizes 8,300", "--block-sizes: each block edge must be in 4..255"},
           {"--modes mip --block-sizes 8", "exclude each other"}}) {
    const RunResult r = run("bench phantom:16 " + args + " --json " + js.string(), dir);
    EXPECT_NE(r.status, 0) << args;
    EXPECT_EQ(error_lines(r.err), 1) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(js)) << args;
  }
}

TEST_F(Cli, BenchReportsEveryLevelWithMedians) {
  const fs::path js = dir / "b.json";
  const RunResult r = run("bench phantom:40x36x30 --frames 3 --size 32x32 --json " + js.string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* level : {"simple", "blocked", "superscalar", "skipping", "parallel"})
    EXPECT_NE(r.out.find(level), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("streaming pass"), std::string::npos) << r.out;
  std::ifstream in(js);
  const std::string j((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(j.find("\"median_ms\""), std::string::npos) << j;
  EXPECT_NE(j.find("\"bricking_ms\""), std::string::npos) << j;
  // Thread scaling (printed with 2 or more threads): 5 repetitions, each with its bound and core probes.
  const RunResult t = run("bench phantom:40x36x30 --frames 2 --size 32x32 --threads 2 --json " + js.string(), dir);
  ASSERT_EQ(t.status, 0) << t.err;
  EXPECT_NE(t.out.find("thread scaling (rotation at 1 / 2 threads"), std::string::npos) << t.out;
  EXPECT_NE(t.out.find("quiet repetitions"), std::string::npos) << t.out;
  std::ifstream tin(js);
  const std::string tj((std::istreambuf_iterator<char>(tin)), {});
  for (const char* key : {"\"thread_speedups\": [", "\"independent_speedups\": [", "\"quiet_speedups\": ["})
    EXPECT_NE(tj.find(key), std::string::npos) << key << " in " << tj;
  const RunResult s = run("bench phantom:40x36x30 --frames 2 --size 32x32 --engine skipping --block-sizes 8,16 --csv " +
                              (dir / "b.csv").string(),
                          dir);
  ASSERT_EQ(s.status, 0) << s.err;
  std::ifstream c(dir / "b.csv");
  std::string header, row;
  std::getline(c, header);
  EXPECT_EQ(header, "block,min_ms,median_ms,avg_ms,max_ms,bricking_ms");
  std::getline(c, row);
  EXPECT_EQ(row.rfind("8,", 0), 0u) << row;
}

TEST_F(Cli, PathIsForcedReportedAndRefusedByName) {
  // A forced path gives the auto path's image where it serves the view, and bench names the paths of its frames.
  const std::string view = " phantom:40x36x30 --elevation 75 --azimuth 20 --size 32x32 --values ";
  const RunResult a = run("render" + view + (dir / "a.npy").string() + " -o " + (dir / "a.png").string(), dir);
  const RunResult p =
      run("render" + view + (dir / "p.npy").string() + " --path planar -o " + (dir / "p.png").string(), dir);
  ASSERT_EQ(a.status, 0) << a.err;
  ASSERT_EQ(p.status, 0) << p.err;
  std::ifstream fa(dir / "a.npy", std::ios::binary), fp(dir / "p.npy", std::ios::binary);
  const std::string va((std::istreambuf_iterator<char>(fa)), {}), vp((std::istreambuf_iterator<char>(fp)), {});
  EXPECT_EQ(va, vp);
  const fs::path js = dir / "b.json";
  const RunResult b =
      run("bench phantom:40x36x30 --frames 4 --size 32x32 --elevations 0,75 --json " + js.string(), dir);
  ASSERT_EQ(b.status, 0) << b.err;
  EXPECT_NE(b.out.find("paths (frames)"), std::string::npos) << b.out;
  EXPECT_NE(b.out.find("column 4"), std::string::npos) << b.out;
  std::ifstream in(js);
  const std::string j((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(j.find("\"paths\": {\"column\": 4}"), std::string::npos) << j;
  const RunResult f = run("bench phantom:40x36x30 --frames 2 --size 32x32 --elevations 75 --path planar", dir);
  ASSERT_EQ(f.status, 0) << f.err;
  EXPECT_NE(f.out.find("planar 2"), std::string::npos) << f.out;
  expect_failure("render phantom:24 --elevation 0 --path steep", "--path: steep cannot serve this view");
  expect_failure("render phantom:24 --path diagonal", "--path: unknown path 'diagonal'");
  expect_failure("render phantom:24 --engine simple --path planar", "--path: planar needs a bricked level");
}

// A full disk (simulated with the shell's file size limit) while writing: one error line naming the file,
// the old file untouched, no temporary file left.
TEST_F(Cli, OutputFailureKeepsOldFiles) {
  const fs::path npy = dir / "v.npy";
  write_bytes(npy, "old");
  const RunResult r =
      run("render phantom:64 --size 256x256 -o " + (dir / "a.png").string() + " --values " + npy.string(), dir,
          "ulimit -f 64; ");
  EXPECT_NE(r.status, 0);
  EXPECT_EQ(error_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(npy.string()), std::string::npos) << r.err;
  EXPECT_EQ(mipcast::test::slurp(npy), "old");
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << "temporary file left: " << e.path();
}

// A movie interrupted by SIGTERM: every frame on disk is complete and no temporary file is left. Tiny
// frames are written about a thousand times a second, so the signal may land while a file is being
// created: a writer that registered its file only after creating it left an empty temporary file in CI
// (and in 22 of 40 runs from a shell). Inside this test that old writer failed only now and then, so this
// is a guard, not a reliable reproducer.
TEST_F(Cli, InterruptedMovieLeavesOnlyCompleteFrames) {
  // Each run is interrupted a little after its first frame exists (start-up time varies, e.g. under ASan).
  std::vector<std::pair<std::string, std::string>> runs{{"phantom:160 --size 300x300", "0.5"}};
  const char* delays[] = {"0.02", "0.05", "0.1", "0.2"};
  for (int i = 0; i < 12; ++i) runs.push_back({"phantom:16 --size 16x16", delays[i % 4]});
  int n = 0;
  for (const auto& run : runs) {
    const fs::path movie = dir / ("movie" + std::to_string(n++));
    const std::string first = (movie / "frame_0000.png").string();
    const std::string cmd = std::string(MIPCAST_EXE) + " rotate " + run.first + " --frames 100000 -o " +
                            movie.string() + " >/dev/null 2>&1 & pid=$!; n=0; while [ ! -e " + first +
                            " ] && [ $n -lt 1000 ]; do sleep 0.02; n=$((n + 1)); done; sleep " + run.second +
                            "; kill -TERM $pid; wait $pid";
    const int rc = std::system(cmd.c_str());
    EXPECT_NE(rc, 0) << run.first;
    int frames = 0;
    for (const auto& e : fs::directory_iterator(movie)) {
      const std::string name = e.path().filename().string();
      EXPECT_EQ(name.find(".tmp."), std::string::npos) << "temporary file left: " << name;
      const std::string png = mipcast::test::slurp(e.path());
      ASSERT_GE(png.size(), 20u) << name;
      EXPECT_EQ(png.substr(1, 3), "PNG") << name;
      EXPECT_EQ(png.substr(png.size() - 8, 4), "IEND") << name;  // the last chunk: the file is whole
      ++frames;
    }
    EXPECT_GT(frames, 0) << run.first;
  }
}

TEST_F(Cli, MemoryLimitIsConfigurable) {
  // 33 MB of voxels over a 16 MiB limit render out of core (docs/brickfile.md); info needs them whole.
  const RunResult ooc = run("render phantom:256 --memory-limit 16 --size 64x64 -o " + (dir / "a.png").string(), dir);
  EXPECT_EQ(ooc.status, 0) << ooc.err;
  EXPECT_NE(ooc.err.find("rendering out of core"), std::string::npos) << ooc.err;
  const RunResult info = run("info phantom:256 --memory-limit 16", dir);
  EXPECT_NE(info.status, 0);
  EXPECT_NE(info.err.find("more than the memory limit of 16777216 bytes"), std::string::npos) << info.err;
  // Under 4 MiB not even one layer of blocks fits (256 x 256 x 49 voxels).
  expect_failure("render phantom:256 --memory-limit 4", "more than the memory limit of 4194304 bytes");
  const RunResult r = run("info phantom:64 --memory-limit 16", dir);
  EXPECT_EQ(r.status, 0) << r.err;
}

// Raw files mapped and bricked from the file, or bricked layer by layer, give the whole load's images and values (the
// reference level loads whole): signed data with and without negative values, 8-bit and big-endian data, and a
// floating-point NIfTI file, whose first layer cannot load alone, so it loads whole.
TEST_F(Cli, MappedAndLayeredBrickingMatchAWholeLoad) {
  const int nx = 70, ny = 61, nz = 53;
  std::string neg, pos, u8, be;
  for (int i = 0; i < nx * ny * nz; ++i) {
    const int v = (i * 7919) % 4001 - 1000;
    const int16_t a = int16_t(v), b = int16_t(v + 1000);
    neg.append(reinterpret_cast<const char*>(&a), 2);
    pos.append(reinterpret_cast<const char*>(&b), 2);
    u8.push_back(char(uint8_t(v)));
    be.push_back(char(uint16_t(b) >> 8));
    be.push_back(char(uint16_t(b) & 255));
  }
  write_bytes(dir / "neg.raw", neg);
  write_bytes(dir / "pos.raw", pos);
  write_bytes(dir / "u8.raw", u8);
  write_bytes(dir / "be.raw", be);
  const std::string dims = " --raw-dims " + std::to_string(nx) + "," + std::to_string(ny) + "," + std::to_string(nz) +
                           " --spacing 0.7,0.8,1.5";
  mipcast::test::write_itk(
      mipcast::test::make_float_itk(30, 28, 26, [](int x, int y, int z) { return 0.25f * float(x * y - z); }),
      (dir / "f.nii").string(), false);
  const std::vector<std::string> inputs = {
      (dir / "neg.raw").string() + dims + " --raw-type i16le", (dir / "pos.raw").string() + dims + " --raw-type i16le",
      (dir / "u8.raw").string() + dims + " --raw-type u8", (dir / "be.raw").string() + dims + " --raw-type u16be",
      (dir / "f.nii").string()};
  for (const std::string& in : inputs)
    for (const std::string& view : {std::string(" --azimuth 30 --elevation 20"), std::string(" --elevation 70")}) {
      const std::string common = "render " + in + view + " --block 16 --size 96x80";
      const RunResult layered =
          run(common + " -o " + (dir / "a.png").string() + " --values " + (dir / "a.npy").string(), dir);
      ASSERT_EQ(layered.status, 0) << layered.err;
      // 8-bit and little-endian 16-bit raw files are mapped, other raw files and NIfTI go by layers.
      const bool mapped = in.find("be.raw") == std::string::npos && in.find("f.nii") == std::string::npos;
      EXPECT_EQ(layered.err.find("\nmapped ") != std::string::npos || layered.err.rfind("mapped ", 0) == 0, mapped)
          << layered.err;
      EXPECT_EQ(layered.err.find("layers and bricked") != std::string::npos, in.find("be.raw") != std::string::npos)
          << layered.err;
      const RunResult whole = run(
          common + " --engine simple -o " + (dir / "b.png").string() + " --values " + (dir / "b.npy").string(), dir);
      ASSERT_EQ(whole.status, 0) << whole.err;
      EXPECT_EQ(mipcast::test::slurp(dir / "a.npy"), mipcast::test::slurp(dir / "b.npy")) << in << view;
      EXPECT_EQ(mipcast::test::slurp(dir / "a.png"), mipcast::test::slurp(dir / "b.png")) << in << view;
    }
}

TEST_F(Cli, MissingFile) { expect_failure("render " + (dir / "nope.nii").string(), "no such file"); }

TEST_F(Cli, EmptyDirectory) {
  fs::create_directories(dir / "empty");
  expect_failure("render " + (dir / "empty").string(), "empty");
}

TEST_F(Cli, DirectoryWithoutDicom) {
  fs::create_directories(dir / "junk");
  write_bytes(dir / "junk" / "a.txt", "hello");
  write_bytes(dir / "junk" / "b.bin", std::string(1000, '\1'));
  expect_failure("render " + (dir / "junk").string(), "no DICOM series");
}

TEST_F(Cli, TruncatedRaw) {
  write_bytes(dir / "v.raw", std::string(100, '\0'));
  expect_failure("render " + (dir / "v.raw").string() + " --raw-dims 10,10,10 --raw-type u8 --spacing 1,1,1",
                 "does not match");
}

TEST_F(Cli, TruncatedMetaImage) {
  write_bytes(dir / "t.mha",
              "ObjectType = Image\nNDims = 3\nDimSize = 10 10 10\nElementType = MET_SHORT\nElementDataFile = LOCAL\n" +
                  std::string(50, '\0'));
  expect_failure("render " + (dir / "t.mha").string(), "t.mha");
}

TEST_F(Cli, DetachedHeaderDimsDisagreeWithData) {
  write_bytes(dir / "d.raw", std::string(2 * 4 * 4 * 4, '\0'));
  write_bytes(dir / "d.nhdr",
              "NRRD0004\ntype: short\ndimension: 3\nsizes: 4 4 40\nendian: little\nencoding: raw\ndata file: d.raw\n");
  expect_failure("render " + (dir / "d.nhdr").string(), "d.nhdr");
}

TEST_F(Cli, TruncatedGzipNifti) {
  // A valid header followed by a cut-off gzip stream.
  write_bytes(dir / "x.nii.gz", std::string("\x1f\x8b\x08\x00\x00\x00\x00\x00\x00\x03", 10) + std::string(20, 'x'));
  expect_failure("render " + (dir / "x.nii.gz").string(), "x.nii.gz");
}

TEST_F(Cli, ZeroAndAbsurdDims) {
  write_bytes(dir / "v.raw", std::string(16, '\0'));
  expect_failure("render " + (dir / "v.raw").string() + " --raw-dims 0,4,4 --raw-type u8 --spacing 1,1,1",
                 "at least 2 voxels");
  expect_failure("render " + (dir / "v.raw").string() +
                     " --raw-dims 999999999,999999999,999999999 --raw-type u16le --spacing 1,1,1",
                 "absurd");
  expect_failure("render phantom:100000x100000x100000", "memory limit");
  write_bytes(dir / "big.mha",
              "ObjectType = Image\nNDims = 3\nDimSize = 1000000 1000000 1000000\nElementType = MET_SHORT\n"
              "ElementDataFile = LOCAL\n");
  expect_failure("render " + (dir / "big.mha").string(), "big.mha");
}

TEST_F(Cli, UnknownRawType) {
  write_bytes(dir / "v.raw", std::string(64, '\0'));
  expect_failure("render " + (dir / "v.raw").string() + " --raw-dims 4,4,4 --raw-type q12 --spacing 1,1,1",
                 "unknown type");
}

TEST_F(Cli, BadOptionValues) {
  expect_failure("render phantom:16 --azimuth abc", "azimuth");
  expect_failure("render phantom:16 --size 0x10", "--size");
  expect_failure("render phantom:16 --size 12xx", "--size");
  expect_failure("render phantom:16 --zoom -1", "--zoom");
  expect_failure("render phantom:16 --window 10", "--window");
  expect_failure("render phantom:16 --window 10,0", "--window");
  expect_failure("render phantom:16 --spacing 1,0,1", "--spacing");
  expect_failure("render phantom:16 --values " + (dir / "v.txt").string(), "--values");
  expect_failure("render phantom:16 --no-such-option", "no-such-option");
  const RunResult r = run("bench phantom:16 --repeats 0", dir);  // bench has no -o
  EXPECT_NE(r.status, 0);
  EXPECT_EQ(error_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("--repeats: must be in 1..1000"), std::string::npos) << r.err;
}

TEST_F(Cli, WindowPresets) {
  const RunResult r = run("render phantom:24 --preset bone -o " + (dir / "a.png").string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(fs::exists(dir / "a.png"));
  EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;  // the phantom is in HU
  const RunResult m = run("rotate phantom:24 --frames 2 --size 24x24 --preset mip-ct -o " + (dir / "m").string(), dir);
  ASSERT_EQ(m.status, 0) << m.err;
  EXPECT_TRUE(fs::exists(dir / "m" / "frame_0001.png"));
  expect_failure("render phantom:16 --preset bone --window 400,1800", "--preset");
  expect_failure("rotate phantom:16 --frames 2 --window 400,1800 --preset bone", "--preset");
  expect_failure("render phantom:16 --preset nope",
                 "--preset: unknown 'nope' (angio, bone, brain, lung, mip-ct, soft)");
  expect_failure("rotate phantom:16 --frames 2 --preset BONE", "--preset: unknown 'BONE'");
}

// A preset (in HU) on a volume whose values are not HU-like (here unsigned, 0..1000: an MR) is allowed, with
// a warning.
TEST_F(Cli, PresetOnNonHuVolumeWarns) {
  std::string bytes;
  for (int i = 0; i < 8 * 8 * 8; ++i) {
    const int v = (i * 37) % 1001;
    bytes.push_back(char(v & 0xff));
    bytes.push_back(char(v >> 8));
  }
  write_bytes(dir / "mr.raw", bytes);
  const std::string in = (dir / "mr.raw").string() + " --raw-dims 8,8,8 --raw-type u16le --spacing 1,1,1";
  const RunResult r = run("render " + in + " --preset angio -o " + (dir / "a.png").string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(fs::exists(dir / "a.png"));
  EXPECT_NE(r.err.find("mipcast: warning: "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("window preset 'angio' is in HU"), std::string::npos) << r.err;
  const RunResult d = run("render " + in + " -o " + (dir / "b.png").string(), dir);
  ASSERT_EQ(d.status, 0) << d.err;
  EXPECT_EQ(d.err.find("window preset"), std::string::npos) << d.err;
}

TEST_F(Cli, OutputDirectoryMissing) {
  const RunResult r = run("render phantom:16 -o " + (dir / "missing" / "a.png").string(), dir);
  EXPECT_NE(r.status, 0);
  EXPECT_EQ(error_lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(dir / "missing"));
}

// Progress bars are drawn on a terminal only (here a pseudo-terminal from script(1)); pipes, files and CI logs
// get the plain lines, and --quiet leaves stderr to errors while stdout keeps the results.
TEST_F(Cli, ProgressOnlyOnATerminal) {
  if (std::system("command -v script >/dev/null 2>&1") != 0) GTEST_SKIP() << "script(1) is missing";
  const std::string args = "rotate phantom:64 --frames 12 --size 64x64 -o " + (dir / "m.gif").string();
  const fs::path typescript = dir / "tty.txt";
  const std::string tty = "script -qec '" + std::string(MIPCAST_EXE) + " " + args + "' /dev/null >" +
                          typescript.string() + " 2>&1 </dev/null";
  ASSERT_EQ(std::system(tty.c_str()), 0);
  const std::string shown = mipcast::test::slurp(typescript);
  EXPECT_NE(shown.find("\rrotate ["), std::string::npos) << shown;
  EXPECT_NE(shown.find("100%  12/12"), std::string::npos) << shown;
  EXPECT_NE(shown.find("\rloading and bricking ["), std::string::npos) << shown;  // layer by layer: one bar
  EXPECT_NE(shown.find("frames written to"), std::string::npos) << shown;

  const std::string quiet_tty = "script -qec '" + std::string(MIPCAST_EXE) + " " + args + " --quiet' /dev/null >" +
                                typescript.string() + " 2>&1 </dev/null";
  ASSERT_EQ(std::system(quiet_tty.c_str()), 0);
  const std::string quiet_shown = mipcast::test::slurp(typescript);
  EXPECT_EQ(quiet_shown.find('['), std::string::npos) << quiet_shown;
  EXPECT_EQ(quiet_shown.find("loaded"), std::string::npos) << quiet_shown;
  EXPECT_NE(quiet_shown.find("frames written to"), std::string::npos) << quiet_shown;

  const RunResult piped = run(args, dir);
  ASSERT_EQ(piped.status, 0) << piped.err;
  EXPECT_EQ(piped.err.find('\r'), std::string::npos) << piped.err;
  EXPECT_EQ(piped.err.find('['), std::string::npos) << piped.err;
  EXPECT_NE(piped.err.find("loaded phantom:64"), std::string::npos) << piped.err;
  EXPECT_NE(piped.out.find("total wall time"), std::string::npos) << piped.out;
}

TEST_F(Cli, QuietLeavesStderrToErrors) {
  const std::string png = (dir / "a.png").string();
  for (const std::string& args : std::vector<std::string>{
           "rotate phantom:32 --frames 3 --size 32x32 -o " + (dir / "f").string(), "render phantom:32 -o " + png,
           "info phantom:16", "export phantom:16 -o " + (dir / "v.nrrd").string(),
           "bench phantom:24 --frames 2 --size 16x16 --repeats 1"}) {
    const RunResult r = run(args + " --quiet", dir);
    EXPECT_EQ(r.status, 0) << args << "\n" << r.err;
    EXPECT_EQ(r.err, "") << args;
    if (args.rfind("render", 0) != 0) {
      EXPECT_NE(r.out, "") << args;  // the results stay on stdout
    }
  }
  const RunResult bad = run("render phantom:16 --zoom -1 --quiet -o " + png, dir);
  EXPECT_NE(bad.status, 0);
  EXPECT_EQ(error_lines(bad.err), 1) << bad.err;
}

// The libraries' modules (src/io/module.hpp) load on first use from beside libmipcast_io; when one is missing, the
// command that needs it fails with one line naming it and leaves no output, and the others still work.
TEST_F(Cli, MissingModuleIsOneLineError) {
  const fs::path work = dir;
  const fs::path build = fs::path(MIPCAST_EXE).parent_path();
  for (const char* lib : {"libmipcast_core.so.0", "libmipcast_io.so.0"}) fs::copy_file(build / lib, work / lib);
  const std::string env = "LD_LIBRARY_PATH=" + work.string() + " ";
  RunResult r = run("render phantom:24 --size 32x32 -o " + (work / "ok.png").string(), work, env);
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(fs::exists(work / "ok.png"));
  r = run("rotate phantom:24 --size 32x32 --frames 2 -o " + (work / "m.gif").string(), work, env);
  EXPECT_NE(r.status, 0);
  EXPECT_EQ(error_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find((work / "libmipcast_movie.so").string()), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(work / "m.gif"));
  ASSERT_EQ(run("export phantom:24 -o " + (work / "v.nrrd").string(), work).status, 0);
  r = run("render " + (work / "v.nrrd").string() + " --size 32x32 -o " + (work / "v.png").string(), work, env);
  EXPECT_NE(r.status, 0);
  EXPECT_EQ(error_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find((work / "libmipcast_itk.so").string()), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(work / "v.png"));
  // With the modules beside the libraries, the same commands work.
  ASSERT_EQ(run("render " + (work / "v.nrrd").string() + " --size 32x32 -o " + (work / "v.png").string(), work).status,
            0);
}

// --depth writes the library's depth of the projection as float32 (H, W), and is refused where no sample gives the
// pixel, or with another file type.
TEST_F(Cli, DepthWritesTheLibrarysDepthAndIsRefusedWhereItHasNone) {
  const std::string view = " phantom:40x36x30 --azimuth 20 --elevation 15 --size 32x24";
  for (const std::string mode : {"mip", "minip"}) {
    const RunResult a = run("render" + view + " --mode " + mode + " -o " + (dir / "a.png").string() + " --depth " +
                                (dir / "d.npy").string(),
                            dir);
    ASSERT_EQ(a.status, 0) << a.err;
    const mipcast::Volume v = mipcast::make_phantom({40, 36, 30});
    const mipcast::Renderer r(v);
    mipcast::ViewParams p;
    p.azimuth = 20;
    p.elevation = 15;
    p.width = 32;
    p.height = 24;
    p.zoom_fit = true;
    p.mode = mipcast::parse_mode(mode);
    const mipcast::View w = r.view(p);
    const mipcast::DepthImage d = r.depth(w, r.render(w).image);
    std::ifstream npy(dir / "d.npy", std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(npy)), {});
    EXPECT_NE(bytes.find("'shape': (24, 32)"), std::string::npos);
    ASSERT_GE(bytes.size(), d.mm.size() * 4);
    EXPECT_EQ(std::memcmp(bytes.data() + bytes.size() - d.mm.size() * 4, d.mm.data(), d.mm.size() * 4), 0) << mode;
  }
  for (const char* mode : {"aip", "vrt"})
    expect_failure("render" + view + " --mode " + mode + " --depth " + (dir / "x.npy").string(),
                   "--depth: for mip, minip, dmip, lmip and mida");
  expect_failure("render" + view + " --depth " + (dir / "x.png").string(), "--depth: writes a .npy file");
  EXPECT_FALSE(fs::exists(dir / "x.npy"));
}

// The depth-enhanced modes' options are refused outside their modes and out of range, before the volume is read.
TEST_F(Cli, EnhancedModeOptionsAreRefusedByNameBeforeLoading) {
  const std::string view = " phantom:40x36x30 --size 32x24";
  expect_failure("render" + view + " --mode dmip --depth-cue 1.5", "--depth-cue: must be in 0..1");
  expect_failure("render" + view + " --mode mip --depth-cue 0.2", "--depth-cue: for --mode dmip");
  expect_failure("render" + view + " --mode dmip --threshold 100", "--threshold: for --mode lmip");
  expect_failure("render" + view + " --mode lmip --threshold abc", "--threshold:");
  expect_failure("render" + view + " --mode mida --mida-gamma 2", "--mida-gamma: must be in -1..1");
  expect_failure("render" + view + " --mode mip --mida-gamma 0.5", "--mida-gamma: for --mode mida");
  expect_failure("render" + view + " --mode mida --shading off", "--shading: mida shades nothing");
  expect_failure("render" + view + " --mode mida --tf ct-bone --window 100,200", "--window: not with --mode mida");
  expect_failure("render" + view + " --mode lmip --mpi", "--mpi: --mode lmip needs each ray's samples in order");
  expect_failure("render" + view + " --mode mipp", "--mode: unknown mode 'mipp' (mip, minip, aip, vrt, dmip");
  const RunResult r = run("render" + view + " --mode dmip --depth-cue 1.5 -o " + (dir / "x.png").string(), dir);
  EXPECT_EQ((r.out + r.err).find("loaded"), std::string::npos) << r.out << r.err;
}

TEST_F(Cli, VrtWritesColourAndValuesAndRefusesBadTransferFunctions) {
  const std::string view = " phantom:40x36x30 --mode vrt --azimuth 20 --elevation 15 --size 32x24";
  const RunResult a = run(
      "render" + view + " --tf ct-angio -o " + (dir / "a.png").string() + " --values " + (dir / "a.npy").string(), dir);
  ASSERT_EQ(a.status, 0) << a.err;
  std::ifstream png(dir / "a.png", std::ios::binary), npy(dir / "a.npy", std::ios::binary);
  const std::string p((std::istreambuf_iterator<char>(png)), {}), v((std::istreambuf_iterator<char>(npy)), {});
  ASSERT_GT(p.size(), 26u);
  EXPECT_EQ(int(uint8_t(p[25])), 2) << "PNG colour type RGB";
  EXPECT_NE(v.find("'descr': '<f4'"), std::string::npos);
  EXPECT_NE(v.find("'shape': (24, 32, 4)"), std::string::npos);
  // A transfer function file that reads back as the preset renders the same values.
  const RunResult j =
      run("render" + view + " --tf ct-angio --values " + (dir / "j0.npy").string() + " -o " + (dir / "j0.png").string(),
          dir);
  ASSERT_EQ(j.status, 0) << j.err;
  write_bytes(dir / "angio.json", mipcast::transfer_function_json(mipcast::transfer_function_preset("ct-angio")));
  const RunResult f = run("render" + view + " --tf " + (dir / "angio.json").string() + " --values " +
                              (dir / "j1.npy").string() + " -o " + (dir / "j1.png").string(),
                          dir);
  ASSERT_EQ(f.status, 0) << f.err;
  std::ifstream j0(dir / "j0.npy", std::ios::binary), j1(dir / "j1.npy", std::ios::binary);
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(j0)), {}),
            std::string((std::istreambuf_iterator<char>(j1)), {}));
  write_bytes(dir / "bad.json", "{\"opacity\": [[0, 0], [-5, 1]], \"color\": [[0, 1, 1, 1]]}");
  write_bytes(dir / "cut.json", "{\"opacity\": [[0, 0], [5");
  write_bytes(dir / "odd.json", "{\"opacity\": [[0, 0]], \"color\": [[0, 1, 1, 1]], \"colour\": 1}");
  expect_failure("render" + view + " --tf nope", "--tf: 'nope' is neither a preset");
  expect_failure("render" + view + " --tf " + (dir / "none.json").string(), "none.json: cannot open");
  expect_failure("render" + view + " --tf " + (dir / "bad.json").string(),
                 "bad.json: not a transfer function: opacity: values must increase");
  expect_failure("render" + view + " --tf " + (dir / "cut.json").string(), "cut.json: not a transfer function");
  expect_failure("render" + view + " --tf " + (dir / "odd.json").string(),
                 "odd.json: not a transfer function: unknown field 'colour'");
  expect_failure("render" + view + " --tf-scale 0", "--tf-scale: must be > 0");
  expect_failure("render" + view + " --shading maybe", "--shading: must be on or off");
  expect_failure("render" + view + " --values " + (dir / "x.nrrd").string(),
                 "--values: vrt writes its RGBA values as .npy");
  expect_failure("render" + view + " --window 0,100", "--window: not with --mode vrt");
  expect_failure("render" + view + " --background 1,2,0", "--background: each channel must be in [0, 1]");
  // A background shows where the rays are not opaque: the PNG over white differs, the values do not.
  ASSERT_EQ(run("render" + view + " --tf ct-angio --background 1,1,1 -o " + (dir / "w.png").string() + " --values " +
                    (dir / "w.npy").string(),
                dir)
                .status,
            0);
  std::ifstream wpng(dir / "w.png", std::ios::binary), wnpy(dir / "w.npy", std::ios::binary);
  EXPECT_NE(std::string((std::istreambuf_iterator<char>(wpng)), {}), p);
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(wnpy)), {}), v);
  expect_failure("render phantom:24 --tf ct-bone",
                 "--tf, --tf-shift, --tf-scale, --shading and --background are for --mode vrt");
  // Colour rotations: RGB PNG frames, and movies whose frames hold colour (the GIF's frames a palette each).
  const std::string turn = " phantom:40x36x30 --mode vrt --tf ct-angio --elevation 15 --size 32x24 --frames 3 -o ";
  ASSERT_EQ(run("rotate" + turn + (dir / "frames").string(), dir).status, 0);
  std::ifstream f0(dir / "frames" / "frame_0002.png", std::ios::binary);
  const std::string fp((std::istreambuf_iterator<char>(f0)), {});
  ASSERT_GT(fp.size(), 26u);
  EXPECT_EQ(int(uint8_t(fp[25])), 2) << "PNG colour type RGB";
  for (const char* ext : {"gif", "webp", "mp4"}) {
    const fs::path m = dir / (std::string("turn.") + ext);
    const RunResult rr = run("rotate" + turn + m.string(), dir);
    ASSERT_EQ(rr.status, 0) << rr.err;
    EXPECT_GT(fs::file_size(m), 100u) << ext;
  }
  std::ifstream gif(dir / "turn.gif", std::ios::binary);
  const std::string g((std::istreambuf_iterator<char>(gif)), {});
  // Each frame's image descriptor (0x2c) carries a local colour table of 256 entries (packed field 0x87).
  size_t local = 0;
  for (size_t at = g.find('\x2c'); at != std::string::npos && at + 9 < g.size(); at = g.find('\x2c', at + 1))
    if (uint8_t(g[at + 9]) == 0x87) ++local;
  EXPECT_GE(local, 3u);
}

// The volume rendering truth (double precision, continuous transfer function) and the engine's trilinear sampling at
// the same oversampling are two implementations of one definition: they agree far beyond what the samplings differ.
TEST_F(Cli, CompareVrtAgreesWithTheTruthAtTheSameSampling) {
  const fs::path js = dir / "c.json";
  const RunResult c =
      run("compare phantom:48x40x36 --mode vrt --tf ct-angio --azimuth 30 --elevation 20 --size 48x40 "
          "--against trilinear:2 --truth-oversample 2 -o " +
              (dir / "c.png").string() + " --json " + js.string(),
          dir);
  ASSERT_EQ(c.status, 0) << c.err;
  std::ifstream in(js);
  const nlohmann::json j = nlohmann::json::parse(in);
  ASSERT_EQ(j["methods"].size(), 2u);
  EXPECT_EQ(j["methods"][0]["name"], "cell");
  const double cell = j["methods"][0]["vs_truth"]["psnr_db"], tri = j["methods"][1]["vs_truth"]["psnr_db"];
  EXPECT_GT(tri, 50.0) << c.out;
  EXPECT_GT(tri, cell + 10) << c.out;
  EXPECT_GT(fs::file_size(dir / "c.png"), 1000u);
}
