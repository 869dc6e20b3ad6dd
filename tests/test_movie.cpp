// Movie output of `mipcast rotate`: each format decoded back (frame count, size, looping), bad names and
// options (one error line, no output, no temporary file), and an interrupted movie (no file at all).
#include <gtest/gtest.h>
#include <webp/demux.h>

#include <array>
#include <cstdio>
#include <map>
#include <memory>

#include "cli_util.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using mipcast::test::error_lines;
using mipcast::test::run;
using mipcast::test::RunResult;

namespace {

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

std::string shell_output(const std::string& cmd) {
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(cmd.c_str(), "r"), pclose);
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while (pipe && (n = fread(buf.data(), 1, buf.size(), pipe.get())) > 0) out.append(buf.data(), n);
  return out;
}

/// ffprobe's width, height and decoded frame count of the first video stream ("" for each when it fails).
std::map<std::string, std::string> probe(const fs::path& movie) {
  const std::string out = shell_output(
      "ffprobe -v error -count_frames -select_streams v:0 -show_entries stream=width,height,nb_read_frames "
      "-of default=noprint_wrappers=1 '" +
      movie.string() + "' 2>&1");
  std::map<std::string, std::string> m;
  std::istringstream in(out);
  std::string line;
  while (std::getline(in, line))
    if (const auto eq = line.find('='); eq != std::string::npos) m[line.substr(0, eq)] = line.substr(eq + 1);
  m["output"] = out;
  return m;
}

class Movie : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = mipcast::test::temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    ASSERT_EQ(std::system("ffprobe -version >/dev/null 2>&1"), 0) << "ffprobe is missing (scripts/install-deps.sh)";
  }
  void rotate_to(const std::string& name) {
    const RunResult r = run("rotate phantom:48 --frames 7 --size 33x31 -o " + (dir / name).string(), dir);
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_NE(r.out.find("7 frames written to"), std::string::npos) << r.out;
    EXPECT_EQ(r.err.find('\r'), std::string::npos) << "progress drawn into a pipe: " << r.err;
  }
  void expect_no_temporaries() {
    for (const auto& e : fs::recursive_directory_iterator(dir))
      EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << "temporary file left: " << e.path();
  }
  // One error line mentioning `needle`, non-zero exit, nothing at `out`, no temporary file.
  void expect_failure(const std::string& args, const fs::path& out, const std::string& needle) {
    const RunResult r = run(args + " -o " + out.string(), dir);
    EXPECT_NE(r.status, 0) << args;
    EXPECT_EQ(error_lines(r.err), 1) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(out)) << args;
    expect_no_temporaries();
  }
  fs::path dir;
};

}  // namespace

// H.264 4:2:0 needs even sizes: a 33x31 rotation is padded to 34x32.
TEST_F(Movie, Mp4) {
  rotate_to("x.mp4");
  const auto p = probe(dir / "x.mp4");
  EXPECT_EQ(p.at("output").find("rror"), std::string::npos) << p.at("output");
  EXPECT_EQ(p.count("nb_read_frames") ? p.at("nb_read_frames") : "", "7") << p.at("output");
  EXPECT_EQ(p.count("width") ? p.at("width") : "", "34") << p.at("output");
  EXPECT_EQ(p.count("height") ? p.at("height") : "", "32") << p.at("output");
  expect_no_temporaries();
}

TEST_F(Movie, WebmKeepsOddSize) {
  rotate_to("x.webm");
  const auto p = probe(dir / "x.webm");
  EXPECT_EQ(p.count("nb_read_frames") ? p.at("nb_read_frames") : "", "7") << p.at("output");
  EXPECT_EQ(p.count("width") ? p.at("width") : "", "33") << p.at("output");
  EXPECT_EQ(p.count("height") ? p.at("height") : "", "31") << p.at("output");
  expect_no_temporaries();
}

TEST_F(Movie, GifLoops) {
  rotate_to("x.gif");
  const auto p = probe(dir / "x.gif");
  EXPECT_EQ(p.count("nb_read_frames") ? p.at("nb_read_frames") : "", "7") << p.at("output");
  EXPECT_EQ(p.count("width") ? p.at("width") : "", "33") << p.at("output");
  EXPECT_EQ(p.count("height") ? p.at("height") : "", "31") << p.at("output");
  // The NETSCAPE2.0 application extension with a repeat count of 0: loop forever.
  const std::string gif = slurp(dir / "x.gif");
  EXPECT_EQ(gif.substr(0, 6), "GIF89a");
  EXPECT_NE(gif.find(std::string("NETSCAPE2.0\x03\x01\x00\x00", 15)), std::string::npos);
}

// FFmpeg 5.1 does not decode animated WebP: libwebp's demuxer and animation decoder check it.
TEST_F(Movie, WebpLoops) {
  rotate_to("x.webp");
  const std::string bytes = slurp(dir / "x.webp");
  WebPData data{reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size()};
  WebPDemuxer* demux = WebPDemux(&data);
  ASSERT_NE(demux, nullptr);
  EXPECT_EQ(WebPDemuxGetI(demux, WEBP_FF_FRAME_COUNT), 7u);
  EXPECT_EQ(WebPDemuxGetI(demux, WEBP_FF_CANVAS_WIDTH), 33u);
  EXPECT_EQ(WebPDemuxGetI(demux, WEBP_FF_CANVAS_HEIGHT), 31u);
  EXPECT_EQ(WebPDemuxGetI(demux, WEBP_FF_LOOP_COUNT), 0u);  // forever
  EXPECT_TRUE(WebPDemuxGetI(demux, WEBP_FF_FORMAT_FLAGS) & ANIMATION_FLAG);
  WebPDemuxDelete(demux);
  WebPAnimDecoderOptions opt;
  ASSERT_TRUE(WebPAnimDecoderOptionsInit(&opt));
  WebPAnimDecoder* dec = WebPAnimDecoderNew(&data, &opt);
  ASSERT_NE(dec, nullptr);
  int decoded = 0, last_ms = -1;
  while (WebPAnimDecoderHasMoreFrames(dec)) {
    uint8_t* rgba;
    int ms;
    ASSERT_TRUE(WebPAnimDecoderGetNext(dec, &rgba, &ms));
    EXPECT_GT(ms, last_ms);
    last_ms = ms;
    ++decoded;
  }
  WebPAnimDecoderDelete(dec);
  EXPECT_EQ(decoded, 7);
}

TEST_F(Movie, FpsAndUppercaseExtension) {
  const RunResult r = run("rotate phantom:24 --frames 3 --size 16x16 --fps 25 -o " + (dir / "y.MP4").string(), dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string out = shell_output(
      "ffprobe -v error -select_streams v:0 -show_entries stream=r_frame_rate -of "
      "default=noprint_wrappers=1:nokey=1 '" +
      (dir / "y.MP4").string() + "'");
  EXPECT_EQ(out, "25/1\n");
}

// A name with '/' at the end, or an existing directory, is a directory of PNG frames whatever its extension.
TEST_F(Movie, DirectoryNames) {
  ASSERT_EQ(run("rotate phantom:24 --frames 2 --size 16x16 -o " + (dir / "a.mp4").string() + "/", dir).status, 0);
  EXPECT_TRUE(fs::exists(dir / "a.mp4" / "frame_0001.png"));
  fs::create_directories(dir / "b.v2");
  ASSERT_EQ(run("rotate phantom:24 --frames 2 --size 16x16 -o " + (dir / "b.v2").string(), dir).status, 0);
  EXPECT_TRUE(fs::exists(dir / "b.v2" / "frame_0001.png"));
}

TEST_F(Movie, BadNamesAndOptions) {
  const std::string rot = "rotate phantom:16 --frames 3 --size 16x16";
  expect_failure(rot, dir / "x.avi", "unknown movie format '.avi'");
  expect_failure(rot, dir / "missing" / "x.mp4", "does not exist");
  EXPECT_FALSE(fs::exists(dir / "missing"));
  expect_failure(rot + " --fps 0", dir / "x.mp4", "--fps");
  expect_failure(rot + " --fps 121", dir / "x.gif", "--fps");
  expect_failure(rot + " --fps abc", dir / "x.webm", "--fps");
  // WebP frames are at most 16383 pixels: the failure comes after rendering, and still leaves nothing.
  expect_failure("rotate phantom:16 --frames 1 --size 16384x2", dir / "x.webp", "x.webp");
}

// SIGTERM in the middle of a movie: no movie file and no temporary file.
TEST_F(Movie, InterruptedMovieLeavesNoFile) {
  for (const char* ext : {"mp4", "webm", "gif", "webp"}) {
    const fs::path movie = dir / (std::string("m.") + ext);
    const std::string tmp_glob = (dir / (std::string(".m.") + ext + ".tmp.")).string() + "*";
    const std::string cmd = std::string(MIPCAST_EXE) + " rotate phantom:64 --size 64x64 --frames 100000 -o " +
                            movie.string() + " >/dev/null 2>&1 & pid=$!; n=0; while ! ls " + tmp_glob +
                            " >/dev/null 2>&1 && [ $n -lt 1000 ]; do sleep 0.02; n=$((n + 1)); done; sleep 0.3; "
                            "kill -TERM $pid; wait $pid";
    const int rc = std::system(cmd.c_str());
    EXPECT_NE(rc, 0) << ext;
    EXPECT_FALSE(fs::exists(movie)) << ext;
    expect_no_temporaries();
  }
}
