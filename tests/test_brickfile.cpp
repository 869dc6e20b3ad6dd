// Brick files (.mipc): save and open give the same renders, the reassembled volume is the original, and every
// damaged, cut or foreign file is refused with one error naming it.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>
#include <xxhash.h>

#include <cstring>
#include <fstream>
#include <random>

#include "cli_util.hpp"
#include "mipcast/brickfile.hpp"
#include "mipcast/error.hpp"
#include "mipcast/io.hpp"
#include "mipcast/reference.hpp"
#include "mipcast/renderer.hpp"
#include "sample_files.hpp"
#include "test_util.hpp"

using namespace mipcast;
using mipcast::test::describe;
using mipcast::test::expect_same;
namespace fs = std::filesystem;

namespace {

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}
void spit(const fs::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }

// The error message of opening `path`, or "" when it opens.
std::string open_error(const fs::path& path) {
  try {
    Renderer::open_bricks(path.string());
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Rewrites the header checksum (XXH3 of the 4096-byte header with its checksum field, bytes 168..175, zero), so
// that a changed header field reaches the checks behind the checksum.
void reseal(std::string& file) {
  std::string h = file.substr(0, 4096);
  std::memset(h.data() + 168, 0, 8);
  const uint64_t sum = XXH3_64bits(h.data(), h.size());
  std::memcpy(file.data() + 168, &sum, 8);
}

}  // namespace

TEST(BrickFile, SavedAndOpenedRendersMatchTheVolume) {
  const fs::path dir = test::temp_dir("brickfile_roundtrip");
  const Volume v = make_phantom({45, 38, 29}, {0.8, 0.9, 1.4});
  for (int B : {8, 17}) {
    const Renderer original(v, {EngineLevel::Parallel, B, 2});
    const fs::path path = dir / ("v" + std::to_string(B) + ".mipc");
    original.save_bricks(path.string(), "source: test\nline two");
    ASSERT_TRUE(is_brick_file(path.string()));
    const Renderer mapped = Renderer::open_bricks(path.string(), {EngineLevel::Parallel, kDefaultBlock, 2});
    EXPECT_EQ(mapped.schedule().block, B);  // the file's block edge
    EXPECT_EQ(mapped.description(), "source: test\nline two");
    EXPECT_EQ(mapped.info().dims, v.dims);
    EXPECT_EQ(mapped.info().spacing, v.spacing);
    EXPECT_EQ(mapped.info().min_raw, v.min_raw);
    EXPECT_EQ(mapped.info().max_raw, v.max_raw);
    EXPECT_EQ(mapped.info().type, v.type);
    const Renderer simple = Renderer::open_bricks(path.string(), {EngineLevel::Simple});
    for (Mode mode : {Mode::Mip, Mode::MinIp, Mode::Aip}) {
      auto views = test::random_views(v.dims, v.spacing, mode, 8, uint32_t(B + int(mode)));
      for (size_t i = 0; i < views.size(); ++i) {
        if (i % 2) views[i].sampling = Sampling::Trilinear;
        const Image ref = render_reference(v, make_view(v.dims, v.spacing, views[i]));
        expect_same(mapped.render(mapped.view(views[i])).image, ref, "mapped " + describe(views[i]));
        expect_same(simple.render(simple.view(views[i])).image, ref, "reassembled " + describe(views[i]));
      }
    }
    BrickFileInfo info;
    const Volume back = read_brick_file(path.string(), &info);
    EXPECT_EQ(back.raw, v.raw);
    EXPECT_EQ(back.dims, v.dims);
    EXPECT_EQ(info.block, B);
  }
}

// The public builder: parts added out of order (each a layer of blocks along z) make the file that saving the whole
// volume makes, byte for byte; a part of another volume is refused.
TEST(BrickFile, BuilderFromPartsInAnyOrderWritesTheSavedFile) {
  const fs::path dir = test::temp_dir("brickfile_builder");
  const std::array<int64_t, 3> dims{33, 27, 40};
  const std::array<double, 3> spacing{0.8, 0.9, 1.2};
  const Volume v = make_phantom(dims, spacing);
  const int B = 12;
  const fs::path saved = dir / "saved.mipc", built = dir / "built.mipc";
  Renderer(v, {EngineLevel::Parallel, B, 1}).save_bricks(saved.string(), "d");
  {
    BrickFileBuilder builder(built.string(), volume_info(v), B, "d");
    for (int64_t z0 : {24, 0, 36, 12}) {  // layers of blocks: planes z0 .. z0 + B (the overlap), within the volume
      const int64_t z1 = std::min(z0 + B, dims[2] - 1);
      builder.add(make_phantom(dims, spacing, {z0, z1}), PartPlace{dims, {0, 0, z0}});
    }
    EXPECT_EQ(builder.min_raw(), v.min_raw);
    EXPECT_EQ(builder.max_raw(), v.max_raw);
    EXPECT_THROW(builder.add(make_phantom({33, 27, 20}, spacing), PartPlace{{33, 27, 20}, {0, 0, 0}}), Error);
    builder.finish(true);
  }
  EXPECT_EQ(slurp(built), slurp(saved));
  EXPECT_EQ(read_brick_file(built.string()).raw, v.raw);
}

TEST(BrickFile, DamagedCutAndForeignFilesAreRefused) {
  const fs::path dir = test::temp_dir("brickfile_bad");
  const Volume v = make_phantom({30, 26, 22});
  const fs::path good = dir / "good.mipc";
  Renderer(v, {EngineLevel::Parallel, 8, 1}).save_bricks(good.string(), "desc");
  const std::string bytes = slurp(good);
  ASSERT_GT(bytes.size(), 8192u);
  ASSERT_EQ(open_error(good), "");
  struct Case {
    std::string name, expect;
    std::string data;
  };
  std::vector<Case> cases;
  auto changed = [&](size_t at, char x) {
    std::string b = bytes;
    b[at] ^= x;
    return b;
  };
  cases.push_back({"empty", "shorter than its header", ""});
  cases.push_back({"header only half", "shorter than its header", bytes.substr(0, 2000)});
  cases.push_back({"foreign", "no brick file signature", std::string(5000, 'x')});
  cases.push_back({"header bit", "header checksum mismatch", changed(30, 1)});
  cases.push_back({"table bit", "block table checksum mismatch", changed(4096 + 3, 1)});
  cases.push_back({"description bit", "description checksum mismatch", [&] {
                     std::string b = bytes;
                     const size_t at = bytes.find("desc");
                     b[at] = 'D';
                     return b;
                   }()});
  cases.push_back({"voxel bit", "voxel data checksum mismatch", changed(bytes.size() - 20000, 4)});
  cases.push_back({"cut short", "cut short", bytes.substr(0, bytes.size() - 100)});
  {
    std::string b = bytes;
    const uint32_t version = 7;
    std::memcpy(b.data() + 8, &version, 4);
    reseal(b);
    cases.push_back({"version", "brick file version 7", b});
  }
  {
    std::string b = bytes;
    const int64_t nx = 60;  // dims whose blocks do not match the layout
    std::memcpy(b.data() + 24, &nx, 8);
    reseal(b);
    cases.push_back({"dims", "layout does not match", b});
  }
  {
    std::string b = bytes;
    const uint32_t B = 300;
    std::memcpy(b.data() + 16, &B, 4);
    reseal(b);
    cases.push_back({"block", "header fields out of range", b});
  }
  {
    std::string b = bytes;
    const double sp = -1;
    std::memcpy(b.data() + 48, &sp, 8);
    reseal(b);
    cases.push_back({"spacing", "spacing out of range", b});
  }
  for (const Case& c : cases) {
    const fs::path p = dir / "bad.mipc";
    spit(p, c.data);
    const std::string err = open_error(p);
    EXPECT_NE(err.find(p.string()), std::string::npos) << c.name << ": " << err;
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
    EXPECT_EQ(err.find('\n'), std::string::npos) << c.name << ": " << err;
    EXPECT_THROW(read_brick_file(p.string()), Error) << c.name;
  }
  EXPECT_NE(open_error(dir / "missing.mipc").find("no such file"), std::string::npos);
  EXPECT_FALSE(is_brick_file((dir / "missing.mipc").string()));
}

TEST(BrickFile, PartsAndTheReferenceLevelCannotBeSaved) {
  const fs::path dir = test::temp_dir("brickfile_parts");
  const Volume v = make_phantom({40, 30, 20});
  EXPECT_THROW(Renderer(v, {EngineLevel::Simple}).save_bricks((dir / "a.mipc").string()), Error);
  const auto planes = split_planes(v.dims, 0, 2, {EngineLevel::Parallel, 8, 1});
  Volume part = v;  // the first part's planes along x
  part.dims[0] = planes[0][1] - planes[0][0] + 1;
  part.raw.clear();
  for (int64_t z = 0; z < v.dims[2]; ++z)
    for (int64_t y = 0; y < v.dims[1]; ++y)
      for (int64_t x = planes[0][0]; x <= planes[0][1]; ++x) part.raw.push_back(v.at(x, y, z));
  part.update_range();
  PartOf whole;
  whole.place.whole_dims = v.dims;
  whole.min_raw = v.min_raw;
  whole.max_raw = v.max_raw;
  const Renderer r(std::move(part), whole, {EngineLevel::Parallel, 8, 1});
  EXPECT_THROW(r.save_bricks((dir / "b.mipc").string()), Error);
  EXPECT_FALSE(fs::exists(dir / "a.mipc"));
  EXPECT_FALSE(fs::exists(dir / "b.mipc"));
}

TEST(BrickFile, CommandsMapTheFileAndGiveTheSameOutputs) {
  const fs::path dir = test::temp_dir("brickfile_cli");
  const std::string d = dir.string();
  auto ok = [&](const std::string& args) {
    const test::RunResult r = test::run(args, dir);
    EXPECT_EQ(r.status, 0) << args << "\n" << r.err;
    return r;
  };
  ok("brick phantom:40x36x30 --block 12 -o " + d + "/p.mipc");
  const std::string view = " --azimuth 25 --elevation 35 --size 50x40 --mode aip --slab 20";
  ok("render phantom:40x36x30" + view + " -o " + d + "/a.png --values " + d + "/a.npy");
  const test::RunResult mapped = ok("render " + d + "/p.mipc" + view + " -o " + d + "/b.png --values " + d + "/b.npy");
  EXPECT_NE(mapped.err.find("mapped"), std::string::npos) << mapped.err;
  EXPECT_EQ(slurp(dir / "a.npy"), slurp(dir / "b.npy"));
  EXPECT_EQ(slurp(dir / "a.png"), slurp(dir / "b.png"));
  ok("export phantom:40x36x30 -o " + d + "/a.nrrd");
  ok("export " + d + "/p.mipc -o " + d + "/b.nrrd");
  EXPECT_EQ(slurp(dir / "a.nrrd"), slurp(dir / "b.nrrd"));
  const test::RunResult info = ok("info " + d + "/p.mipc");
  EXPECT_NE(info.out.find("mipcast brick file"), std::string::npos);
  EXPECT_NE(info.out.find("source: phantom:40x36x30"), std::string::npos) << info.out;
  // Errors: one line, non-zero exit, no output.
  struct Bad {
    std::string args, expect;
  };
  const Bad bad[] = {
      {"brick phantom:20 -o " + d + "/x.png", "brick writes .mipc files"},
      {"brick phantom:20 --block 2 -o " + d + "/x.mipc", "--block"},
      {"brick " + d + "/missing.nii -o " + d + "/x.mipc", "no such file"},
      {"render " + d + "/p.mipc --spacing 1,1,1 -o " + d + "/x.png", "--spacing: not with a brick file"},
      {"render " + d + "/missing.mipc -o " + d + "/x.png", "missing.mipc"},
  };
  for (const Bad& b : bad) {
    const test::RunResult r = test::run(b.args, dir);
    EXPECT_NE(r.status, 0) << b.args;
    EXPECT_EQ(test::error_lines(r.err), 1) << b.args << "\n" << r.err;
    EXPECT_NE(r.err.find(b.expect), std::string::npos) << b.args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(dir / "x.png"));
    EXPECT_FALSE(fs::exists(dir / "x.mipc"));
  }
}

TEST(BrickFile, LayerByLayerBrickingEqualsBrickingTheLoadedVolume) {
  const fs::path dir = test::temp_dir("brickfile_stream");
  // Inputs that load in parts (phantom, raw, DICOM series, NIfTI) and one that does not (NRRD).
  fs::create_directories(dir / "series");
  test::write_dicom_series(dir / "series", 23, 1.5, "1.2.826.0.1.3680043.2.1125.77");
  const auto itk = test::make_itk(26, 21, 31, {0.7, 0.8, 1.1});
  test::write_itk(itk, (dir / "v.nii").string(), false);
  test::write_itk(itk, (dir / "v.nrrd").string(), false);
  {
    std::ofstream raw(dir / "v.raw", std::ios::binary);  // int16 without a negative value: stored as uint16
    for (int i = 0; i < 27 * 19 * 25; ++i) {
      const int16_t v = int16_t((i * 37) % 3000);
      raw.write(reinterpret_cast<const char*>(&v), 2);
    }
  }
  struct Input {
    std::vector<std::string> inputs;
    LoadOptions opt;
    bool streamed;
  };
  std::vector<Input> cases = {{{"phantom:41x37x53"}, {}, true},
                              {{(dir / "series").string()}, {}, true},
                              {{(dir / "v.nii").string()}, {}, true},
                              {{(dir / "v.nrrd").string()}, {}, true},
                              {{(dir / "v.raw").string()}, {}, false}};
  cases.back().opt.raw_dims = std::array<int64_t, 3>{27, 19, 25};
  cases.back().opt.raw_type = "i16le";
  cases.back().opt.spacing = std::array<double, 3>{1, 1, 1.5};
  for (const Input& c : cases) {
    SCOPED_TRACE(c.inputs.front());
    const Loaded l = load_volume(c.inputs, c.opt);
    const fs::path out = dir / "out.mipc";
    double last = 0;
    const BrickedInput b = brick_input_to_file(c.inputs, c.opt, 8, out.string(), "test", [&](double f) {
      EXPECT_GE(f, last);
      last = f;
    });
    EXPECT_EQ(last, 1.0);
    // Raw int16 data without negative values is bricked in layers, then again whole to store it as uint16.
    EXPECT_EQ(b.streamed, c.streamed);
    EXPECT_EQ(b.volume.dims, l.volume.dims);
    const Renderer mapped = Renderer::open_bricks(out.string());
    EXPECT_EQ(mapped.info().type, l.volume.type);
    EXPECT_EQ(mapped.info().min_raw, l.volume.min_raw);
    EXPECT_EQ(mapped.info().max_raw, l.volume.max_raw);
    EXPECT_EQ(mapped.description().rfind("test\nformat: ", 0), 0u) << mapped.description();
    BrickFileInfo info;
    EXPECT_EQ(read_brick_file(out.string(), &info).raw, l.volume.raw);
    for (const ViewParams& p : test::random_views(l.volume.dims, l.volume.spacing, Mode::Mip, 6, 5))
      expect_same(mapped.render(mapped.view(p)).image,
                  render_reference(l.volume, make_view(l.volume.dims, l.volume.spacing, p)), describe(p));
  }
  EXPECT_THROW(brick_input_to_file({(dir / "missing.nii").string()}, {}, 8, (dir / "x.mipc").string(), ""), Error);
  EXPECT_THROW(brick_input_to_file({"phantom:20"}, {}, 3, (dir / "x.mipc").string(), ""), Error);
  EXPECT_FALSE(fs::exists(dir / "x.mipc"));
}

namespace {
// The peak resident set (bytes) of the command `args`: run from a child process of its own, whose waited children
// are only that command.
long peak_rss_of(const std::string& args, const fs::path& dir, const std::string& prefix) {
  int fd[2];
  if (pipe(fd) != 0) return -1;
  const pid_t pid = fork();
  if (pid == 0) {
    close(fd[0]);
    const test::RunResult r = test::run(args, dir, prefix);
    rusage u{};
    getrusage(RUSAGE_CHILDREN, &u);
    const long peak = r.status == 0 ? u.ru_maxrss * 1024 : -1;
    (void)!write(fd[1], &peak, sizeof peak);
    _exit(0);
  }
  close(fd[1]);
  long peak = -1;
  if (read(fd[0], &peak, sizeof peak) != sizeof peak) peak = -1;
  close(fd[0]);
  waitpid(pid, nullptr, 0);
  return peak;
}
}  // namespace

// Out of core, volume rendering gives the blocks it read back past the budget as the projections do: its peak stays
// near theirs (it was 3 times theirs, the whole brick file resident, when it did not).
TEST(BrickFile, VolumeRenderingOutOfCoreKeepsToTheBudget) {
#if defined(__SANITIZE_THREAD__)
  GTEST_SKIP() << "ThreadSanitizer's shadow of the pages read stays resident when the pages are given back";
#endif
  const fs::path dir = test::temp_dir("brickfile_ooc_vrt");
  fs::create_directories(dir / "tmp");
  const std::string prefix = "TMPDIR=" + (dir / "tmp").string() + " ";
  const std::string args = "render phantom:512x512x376 --memory-limit 100 --size 256x256 --elevation 30 -q -o " +
                           (dir / "x.png").string() + " --mode ";
  const long mip = peak_rss_of(args + "mip", dir, prefix), vrt = peak_rss_of(args + "vrt", dir, prefix);
  ASSERT_GT(mip, 0);
  ASSERT_GT(vrt, 0);
  EXPECT_LT(double(vrt), 1.25 * double(mip) + 10e6) << "peak of vrt " << vrt << " bytes, of mip " << mip;
  EXPECT_TRUE(fs::is_empty(dir / "tmp"));
  fs::remove_all(dir);
}

TEST(BrickFile, VolumesOverTheMemoryLimitRenderOutOfCore) {
  const fs::path dir = test::temp_dir("brickfile_ooc");
  const std::string d = dir.string();
  fs::create_directories(dir / "tmp");
  const std::string view = " --azimuth 40 --elevation 25 --size 60x50 -o " + d + "/";
  auto run = [&](const std::string& args) { return test::run(args, dir, "TMPDIR=" + d + "/tmp "); };
  // 1 MiB holds the first volume (1.0 MB) but not its bricks; 2 MiB does not hold the second (2.2 MB); a layer of
  // blocks fits both.
  const std::pair<std::string, std::string> cases[] = {{"phantom:90x80x70", "1"}, {"phantom:120x100x90", "2"}};
  for (const auto& [input, limit] : cases) {
    const test::RunResult in_memory = run("render " + input + view + "a.png --values " + d + "/a.npy");
    ASSERT_EQ(in_memory.status, 0) << in_memory.err;
    const test::RunResult ooc =
        run("render " + input + " --block 8 --memory-limit " + limit + view + "b.png --values " + d + "/b.npy");
    ASSERT_EQ(ooc.status, 0) << ooc.err;
    EXPECT_NE(ooc.err.find("rendering out of core"), std::string::npos) << ooc.err;
    EXPECT_EQ(slurp(dir / "a.npy"), slurp(dir / "b.npy")) << input;
    EXPECT_TRUE(fs::is_empty(dir / "tmp")) << "a temporary brick file was left behind";
  }
}

// Every format goes out of core when its volume does not fit the limit, compressed ones through one decompression
// into a temporary twin, with the values of the render in memory; nothing is left in the temporary directory.
TEST(BrickFile, EveryFormatRendersOutOfCore) {
  const fs::path dir = test::temp_dir("brickfile_ooc_formats");
  const std::string d = dir.string();
  fs::create_directories(dir / "tmp");
  const auto img = test::make_itk(120, 100, 90, {0.8, 0.7, 1.25});
  std::vector<std::string> inputs;
  for (const auto& [name, compress] : std::vector<std::pair<std::string, bool>>{{"v.nii", false},
                                                                                {"v.nii.gz", true},
                                                                                {"v.nrrd", false},
                                                                                {"z.nrrd", true},
                                                                                {"v.mha", false},
                                                                                {"z.mha", true},
                                                                                {"v.nhdr", false},
                                                                                {"z.mhd", true}}) {
    test::write_itk(img, (dir / name).string(), compress);
    inputs.push_back((dir / name).string());
  }
  const std::string view = " --azimuth 40 --elevation 25 --size 60x50 -o " + d + "/";
  auto run = [&](const std::string& args) { return test::run(args, dir, "TMPDIR=" + d + "/tmp "); };
  for (const std::string& input : inputs) {
    SCOPED_TRACE(input);
    const test::RunResult in_memory = run("render " + input + view + "a.png --values " + d + "/a.npy");
    ASSERT_EQ(in_memory.status, 0) << in_memory.err;
    const test::RunResult ooc =
        run("render " + input + " --block 8 --memory-limit 2" + view + "b.png --values " + d + "/b.npy");
    ASSERT_EQ(ooc.status, 0) << ooc.err;
    EXPECT_NE(ooc.err.find("rendering out of core"), std::string::npos) << ooc.err;
    EXPECT_EQ(slurp(dir / "a.npy"), slurp(dir / "b.npy"));
    EXPECT_TRUE(fs::is_empty(dir / "tmp")) << "a temporary file was left behind";
  }
  // A compressed file cut short is refused out of core too, naming it, and leaves nothing behind.
  const std::string z = slurp(dir / "z.nrrd");
  std::ofstream(dir / "cut.nrrd", std::ios::binary) << z.substr(0, z.size() * 2 / 3);
  const test::RunResult cut = run("render " + d + "/cut.nrrd --block 8 --memory-limit 2" + view + "c.png");
  EXPECT_EQ(cut.status, 1);
  EXPECT_NE(cut.err.find(d + "/cut.nrrd: cut short"), std::string::npos) << cut.err;
  EXPECT_EQ(cut.err.find(".mipcast-twin"), std::string::npos) << cut.err;
  EXPECT_FALSE(fs::exists(dir / "c.png"));
  EXPECT_TRUE(fs::is_empty(dir / "tmp")) << "a temporary file was left behind";
  fs::remove_all(dir);
}

// Float voxels, whose mapping to 16 bits needs the whole volume's range, cannot load in layers: bricked whole, with
// the file's own values (a float .nii or .nrrd was refused as a part before).
TEST(BrickFile, FloatVolumesAreBrickedWhole) {
  const fs::path dir = test::temp_dir("brickfile_float");
  const auto img = test::make_float_itk(30, 20, 25, [](int x, int y, int z) { return 0.25f * float(x * y - z); });
  for (const std::string name : {"f.nii", "f.nrrd", "f.mha", "g.nii.gz"}) {
    SCOPED_TRACE(name);
    const std::string in = (dir / name).string(), out = (dir / "f.mipc").string();
    test::write_itk(img, in, name == "g.nii.gz");
    const BrickedInput b = brick_input_to_file({in}, {}, 8, out, "test");
    EXPECT_FALSE(b.streamed);
    const Loaded l = load_volume({in}, {});
    const Renderer mapped = Renderer::open_bricks(out);
    EXPECT_EQ(mapped.info().min_raw, l.volume.min_raw);
    EXPECT_EQ(mapped.info().max_raw, l.volume.max_raw);
    BrickFileInfo info;
    EXPECT_EQ(read_brick_file(out, &info).raw, l.volume.raw);
    for (const ViewParams& p : test::random_views(l.volume.dims, l.volume.spacing, Mode::Mip, 3, 7))
      expect_same(mapped.render(mapped.view(p)).image,
                  render_reference(l.volume, make_view(l.volume.dims, l.volume.spacing, p)), describe(p));
  }
  fs::remove_all(dir);
}

// Interrupted at any point of an out-of-core render of a compressed file (decompressing into its twin, bricking,
// rendering), the command leaves nothing in the temporary directory.
TEST(BrickFile, InterruptedOutOfCoreRenderLeavesNothing) {
  const fs::path dir = test::temp_dir("brickfile_ooc_signal");
  fs::create_directories(dir / "tmp");
  const std::string in = (dir / "z.nii.gz").string();
  test::write_itk(test::make_itk(200, 180, 160, {1, 1, 1}), in, true);
  for (const int ms : {20, 60, 150, 400}) {
    SCOPED_TRACE(ms);
    const std::string cmd = "TMPDIR=" + (dir / "tmp").string() + " " + MIPCAST_EXE + " render " + in +
                            " --memory-limit 4 --block 16 -q -o " + (dir / "o.png").string() + " & sleep " +
                            std::to_string(ms / 1000.0) + "; kill -TERM $! 2>/dev/null; wait";
    std::system(cmd.c_str());
    EXPECT_TRUE(fs::is_empty(dir / "tmp")) << "a temporary file was left behind";
    for (const auto& e : fs::directory_iterator(dir))
      EXPECT_EQ(e.path().filename().string().find(".mipcast-twin"), std::string::npos) << e.path();
  }
  fs::remove_all(dir);
}
