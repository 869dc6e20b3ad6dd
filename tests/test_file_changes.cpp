// Files that change while mipcast maps them (docs/robustness.md, "Files that change while mapped"): a brick file or
// raw input truncated, shrunk or rewritten in use gives one Error naming the file, and the process lives on.
// Without the watch (src/util/mapping_watch.cpp) the first read past the file's new end ends the test process with
// SIGBUS (so do the truncations below that the per-frame check does not see first), and a file truncated and grown
// again renders zeros without an error.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <fstream>
#include <thread>

#include "cli_util.hpp"
#include "mipcast/error.hpp"
#include "mipcast/load.hpp"
#include "mipcast/renderer.hpp"
#include "mipcast/volume.hpp"
#include "src/render/brickfile.hpp"
#include "src/render/engine.hpp"
#include "mipcast/mapping_watch.hpp"
#include "test_util.hpp"

using namespace mipcast;
namespace fs = std::filesystem;

namespace {

// The error of a file that changed while mapped, naming it.
void expect_changed_error(const std::function<void()>& f, const std::string& path) {
  try {
    f();
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(path + ": changed while in use"), std::string::npos) << m;
  }
}

void truncate_to(const fs::path& p, off_t bytes) { ASSERT_EQ(::truncate(p.c_str(), bytes), 0) << std::strerror(errno); }

// A brick file of the phantom (dims d) in dir.
fs::path brick_file(const fs::path& dir, const std::string& name, const std::array<int64_t, 3>& d) {
  const fs::path path = dir / name;
  Renderer(make_phantom(d, {0.9, 0.8, 1.1}), {EngineLevel::Parallel, 16, 2}).save_bricks(path.string(), "test");
  return path;
}

ViewParams some_view() {
  ViewParams p;
  p.azimuth = 30;
  p.elevation = 20;
  p.width = p.height = 48;
  return p;
}

}  // namespace

TEST(FileChanges, WatchedMappingReadsZerosInsteadOfSigbus) {
  const fs::path dir = test::temp_dir("changes_watch");
  const fs::path path = dir / "f.bin";
  const size_t bytes = 64 * 4096;
  std::ofstream(path, std::ios::binary) << std::string(bytes, '\x5a');
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  ASSERT_GE(fd, 0);
  struct stat st {};
  ASSERT_EQ(fstat(fd, &st), 0);
  void* p = mmap(nullptr, bytes, PROT_READ, MAP_PRIVATE, fd, 0);
  ASSERT_NE(p, MAP_FAILED);
  {
    const MappingWatch watch(p, bytes, fd, st, path.string());
    ::close(fd);
    const volatile uint8_t* v = static_cast<const uint8_t*>(p);
    EXPECT_EQ(v[bytes - 1], 0x5a);
    EXPECT_FALSE(watch.changed());
    EXPECT_NO_THROW(watch.check());
    truncate_to(path, off_t(bytes / 2));
    EXPECT_FALSE(watch.faulted());
    size_t sum = 0;
    for (size_t i = 0; i < bytes; i += 512) sum += v[i];  // past the new end: SIGBUS without the watch
    EXPECT_LT(sum, size_t(0x5a) * (bytes / 512));         // zeros from the fault on
    EXPECT_TRUE(watch.faulted());
    EXPECT_TRUE(watch.changed());
    expect_changed_error([&] { watch.check(); }, path.string());
    EXPECT_EQ(v[0], 0);  // the whole mapping reads zeros now
  }
  munmap(p, bytes);
}

TEST(FileChanges, FaultsOutsideWatchedMappingsStillEndTheProcess) {
  // The handler chains to the default action: an unwatched mapping of a truncated file still raises SIGBUS.
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const fs::path dir = test::temp_dir("changes_unwatched");
  const fs::path watched = brick_file(dir, "w.mipc", {20, 20, 20});
  const Renderer r = Renderer::open_bricks(watched.string());  // the handler is installed
  const fs::path path = dir / "g.bin";
  std::ofstream(path, std::ios::binary) << std::string(8 * 4096, 'x');
  // 41..43: the read came back (the failure). Under AddressSanitizer the previous handler is its own, which reports
  // the fault and ends the process its way.
  auto ended_by_the_fault = [](int status) {
#if defined(__SANITIZE_ADDRESS__)
    return !(WIFEXITED(status) && WEXITSTATUS(status) >= 41 && WEXITSTATUS(status) <= 43);
#else
    return WIFSIGNALED(status) && WTERMSIG(status) == SIGBUS;
#endif
  };
  EXPECT_EXIT(
      {
        const int fd = ::open(path.c_str(), O_RDONLY);
        const volatile char* v = static_cast<const char*>(mmap(nullptr, 8 * 4096, PROT_READ, MAP_PRIVATE, fd, 0));
        if (::ftruncate(::open(path.c_str(), O_WRONLY), 0) != 0) _exit(43);
        _exit(v[5 * 4096] == 'x' ? 41 : 42);
      },
      ended_by_the_fault, "");
  EXPECT_NO_THROW(r.render(r.view(some_view())));
}

TEST(FileChanges, TruncatedBrickFileIsAnErrorNamingIt) {
  const fs::path dir = test::temp_dir("changes_truncated");
  for (int threads : {1, 2}) {
    for (off_t to : {off_t(-1), off_t(0)}) {  // -1: to half its size
      SCOPED_TRACE("threads " + std::to_string(threads) + ", to " + std::to_string(to));
      const fs::path path = brick_file(dir, "v.mipc", {70, 60, 50});
      const Renderer r = Renderer::open_bricks(path.string(), {EngineLevel::Parallel, kDefaultBlock, threads});
      const View view = r.view(some_view());
      EXPECT_NO_THROW(r.render(view));
      truncate_to(path, to < 0 ? off_t(fs::file_size(path) / 2) : to);
      expect_changed_error([&] { r.render(view); }, path.string());
      expect_changed_error([&] { r.render_partial(view); }, path.string());
      ViewParams aip = some_view();
      aip.mode = Mode::Aip;
      expect_changed_error([&] { r.render_partial(r.view(aip)); }, path.string());
      expect_changed_error([&] { r.render(view); }, path.string());  // and every later frame
      EXPECT_EQ(r.info().dims[0], 70);                               // the renderer itself is fine
    }
  }
}

TEST(FileChanges, BrickFileTruncatedAndGrownAgainIsAnError) {
  // The size is the old one again and the lost pages read zeros, without a fault: the file's modification time
  // tells. Without the check the render succeeds with the zeros.
  const fs::path dir = test::temp_dir("changes_regrown");
  const fs::path path = brick_file(dir, "v.mipc", {70, 60, 50});
  const Renderer r = Renderer::open_bricks(path.string());
  const View view = r.view(some_view());
  r.render(view);
  const auto size = fs::file_size(path);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));  // past the file system's timestamp granularity
  truncate_to(path, 4096);
  truncate_to(path, off_t(size));
  expect_changed_error([&] { r.render(view); }, path.string());
}

TEST(FileChanges, BrickFileRewrittenInPlaceIsAnError) {
  const fs::path dir = test::temp_dir("changes_rewritten");
  const fs::path path = brick_file(dir, "v.mipc", {40, 40, 40});
  const Renderer r = Renderer::open_bricks(path.string());
  const View view = r.view(some_view());
  r.render(view);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const int fd = ::open(path.c_str(), O_WRONLY);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(::pwrite(fd, "\xff\xff", 2, off_t(fs::file_size(path) - 4096)), 2);
  ::close(fd);
  expect_changed_error([&] { r.render(view); }, path.string());
}

TEST(FileChanges, BrickFileReplacedByRenameKeepsRenderingTheOld) {
  // A rename over the path leaves the mapped file (its inode) as it was: the old data render on, correctly.
  const fs::path dir = test::temp_dir("changes_renamed");
  const fs::path path = brick_file(dir, "v.mipc", {40, 40, 40});
  const Renderer r = Renderer::open_bricks(path.string());
  const View view = r.view(some_view());
  const RenderResult before = r.render(view);
  const fs::path other = brick_file(dir, "other.mipc", {40, 40, 40});
  truncate_to(other, 4096);
  fs::rename(other, path);
  const RenderResult after = r.render(view);
  EXPECT_EQ(after.image.raw, before.image.raw);
}

TEST(FileChanges, PagesLostDuringAFrameFailTheFrame) {
  // The per-frame check sees a file changed between frames; this one maps the file as the engine does, but watched
  // against the truncated file's state, so that the check passes and the frame's own reads fault (the case of a
  // truncation during a frame). Without the handler: SIGBUS.
  const fs::path dir = test::temp_dir("changes_in_frame");
  for (int threads : {1, 2})
    for (Mode mode : {Mode::Mip, Mode::MinIp, Mode::Aip}) {
      SCOPED_TRACE("threads " + std::to_string(threads) + ", mode " + std::to_string(int(mode)));
      const fs::path path = brick_file(dir, "v.mipc", {70, 60, 50});
      BrickFile f = open_brick_file(path.string());
      const size_t elems = f.bricks.data.size();
      const size_t data_at = fs::file_size(path) - elems * 2;
      truncate_to(path, off_t(data_at + 4096));
      const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
      ASSERT_GE(fd, 0);
      struct stat now {};
      ASSERT_EQ(fstat(fd, &now), 0);
      f.bricks.data = ZeroBuffer::map_file(fd, data_at, elems, path.string(), false, now);
      ::close(fd);
      const Engine e(std::move(f.bricks), f.info, {EngineLevel::Parallel, kDefaultBlock, threads});
      ViewParams p = some_view();
      p.mode = mode;
      const ViewSetup view = make_view(f.info.dims, f.info.spacing, p);
      std::vector<uint16_t> out(size_t(view.width) * size_t(view.height));
      expect_changed_error([&] { e.render_into(view, 0, out.data(), nullptr, nullptr); }, path.string());
      EXPECT_TRUE(e.bricks().data.watch()->faulted());
      expect_changed_error([&] { e.render_into(view, 0, out.data(), nullptr, nullptr); }, path.string());
    }
}

TEST(FileChanges, RawInputTruncatedBeforeBrickingIsAnError) {
  // A raw file mapped to brick from (map_input), truncated before the bricking reads it: the copy faults.
  const fs::path dir = test::temp_dir("changes_raw");
  const fs::path path = dir / "v.raw";
  const std::array<int64_t, 3> d{64, 48, 40};
  std::string bytes(size_t(d[0] * d[1] * d[2]) * 2, '\0');
  for (size_t i = 0; i < bytes.size(); i += 2) bytes[i] = char(i * 7 % 251);
  std::ofstream(path, std::ios::binary) << bytes;
  LoadOptions lo;
  lo.raw_dims = d;
  lo.raw_type = "u16le";
  lo.spacing = std::array<double, 3>{1, 1, 1};
  for (int threads : {1, 2}) {
    std::unique_ptr<MappedInput> m = map_input({path.string()}, lo);
    ASSERT_TRUE(m);
    truncate_to(path, threads == 2 ? 0 : off_t(bytes.size() / 3));
    expect_changed_error(
        [&] {
          bool given = false;
          Renderer::from_parts(
              [&](BufferPart& part) {
                if (given) return false;
                given = true;
                part.buffer = m->buffer;
                part.file_mapping = true;
                return true;
              },
              {EngineLevel::Parallel, kDefaultBlock, threads});
        },
        path.string());
    std::ofstream(path, std::ios::binary) << bytes;
  }
}

TEST(FileChanges, RotateOfABrickFileTruncatedMidwayFailsAndLeavesNothing) {
  for (const std::string out : {"frames", "m.gif"}) {
    SCOPED_TRACE(out);
    const fs::path dir = test::temp_dir("changes_rotate");
    const fs::path path = brick_file(dir, "v.mipc", {96, 96, 96}), target = dir / "out" / out;
    fs::create_directories(dir / "out");
    test::RunResult r{};
    std::thread rotate([&] {
      r = test::run("rotate " + path.string() + " --frames 2000 --size 64x64 -q -o " + target.string(), dir);
    });
    // Once the first frame is on disk (a frame file, or the movie's temporary file), the file loses its second half.
    bool seen = false;
    for (int i = 0; i < 1200 && !seen; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(25));
      std::error_code ec;
      seen = fs::exists(target / "frame_0000.png", ec) || !fs::is_empty(dir / "out", ec);
    }
    EXPECT_TRUE(seen);
    truncate_to(path, off_t(fs::file_size(path) / 2));
    rotate.join();
    EXPECT_EQ(r.status, 1) << r.err;
    EXPECT_EQ(test::error_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find("mipcast: error: " + path.string() + ": changed while in use"), std::string::npos) << r.err;
    EXPECT_TRUE(fs::is_empty(dir / "out")) << "output left behind";
  }
}
