// mipcast serve: the API answers what `mipcast render` writes, over HTTP and as WebSocket messages; errors name
// the parameter; nothing but the page and the API is served; a newer request of a client cancels its older render.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <cmath>
#include <cstring>
#include <future>
#include <iomanip>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "cli_util.hpp"
#include "mipcast/vrt.hpp"
#include "test_util.hpp"

namespace mipcast {
namespace {

namespace fs = std::filesystem;

std::string slurp_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

/// A running `mipcast serve` on a free port, stopped at the end.
class Served {
 public:
  explicit Served(const std::string& args) {
    dir_ = test::temp_dir("serve");
    const std::string out = (dir_ / "out.txt").string();
    pid_ = fork();
    if (pid_ == 0) {
      const std::string cmd = std::string("exec ") + MIPCAST_EXE + " serve " + args + " --port 0 -q >" + out + " 2>" +
                              (dir_ / "err.txt").string();
      execl("/bin/sh", "sh", "-c", cmd.c_str(), nullptr);
      _exit(127);
    }
    for (int i = 0; i < 600 && url_.empty(); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      const std::string s = slurp_file(out);
      const size_t at = s.find("http://");
      if (at != std::string::npos && s.find('\n', at) != std::string::npos) url_ = s.substr(at, s.find('\n', at) - at);
    }
    if (url_.empty()) ADD_FAILURE() << "server did not start: " << slurp_file(dir_ / "err.txt");
    const size_t colon = url_.rfind(':');
    host_ = url_.substr(7, colon - 7);
    port_ = std::stoi(url_.substr(colon + 1));
  }
  ~Served() { stop(); }
  /// SIGTERM; the exit status.
  int stop() {
    if (pid_ <= 0) return -1;
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  int port() const { return port_; }
  pid_t pid() const { return pid_; }
  httplib::Client client() const {
    httplib::Client c(host_, port_);
    c.set_read_timeout(120, 0);
    return c;
  }
  const std::string& host() const { return host_; }
  /// The WebSocket listener's port, from /api/info.
  int ws_port() const {
    auto c = client();
    const auto info = c.Get("/api/info");
    return info ? nlohmann::json::parse(info->body).value("websocket", 0) : 0;
  }
  const fs::path& dir() const { return dir_; }

 private:
  pid_t pid_ = -1;
  fs::path dir_;
  std::string url_, host_;
  int port_ = 0;
};

TEST(Serve, RenderAnswersWhatTheRenderCommandWrites) {
  const Served s("phantom:64x56x48 --spacing 0.8,0.8,1");
  EXPECT_EQ(s.host(), "127.0.0.1");  // loopback by default
  auto c = s.client();
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"azimuth=30&elevation=20&size=96x80", "--azimuth 30 --elevation 20 --size 96x80"},
      {"azimuth=-70&elevation=55&size=64x64&zoom=1.5&mode=minip",
       "--azimuth -70 --elevation 55 --size 64x64 --zoom 1.5 --mode minip"},
      {"azimuth=10&size=72x60&mode=aip&slab=12&slab-offset=3&window=0,800",
       "--azimuth 10 --size 72x60 --mode aip --slab 12 --slab-offset 3 --window 0,800"},
      {"elevation=-90&crop=5,40,2,50,10,40&preset=angio", "--elevation -90 --crop 5,40,2,50,10,40 --preset angio"},
      {"azimuth=40&perspective=40&distance=150&size=64x64",
       "--azimuth 40 --perspective 40 --distance 150 --size 64x64"},
  };
  for (const auto& [query, flags] : cases) {
    SCOPED_TRACE(query);
    const auto png = c.Get("/api/render?" + query + "&format=png");
    ASSERT_TRUE(png);
    ASSERT_EQ(png->status, 200) << png->body;
    EXPECT_EQ(png->get_header_value("Content-Type"), "image/png");
    EXPECT_TRUE(png->has_header("X-Render-Ms"));
    EXPECT_TRUE(png->has_header("X-Encode-Ms"));
    const auto npy = c.Get("/api/render?" + query + "&format=npy");
    ASSERT_TRUE(npy);
    ASSERT_EQ(npy->status, 200) << npy->body;
    const fs::path out = s.dir() / "r.png", values = s.dir() / "r.npy";
    const test::RunResult r = test::run("render phantom:64x56x48 --spacing 0.8,0.8,1 " + flags + " -o " + out.string() +
                                            " --values " + values.string() + " -q",
                                        s.dir());
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_TRUE(png->body == slurp_file(out)) << "PNG bytes differ";
    EXPECT_TRUE(npy->body == slurp_file(values)) << "npy bytes differ";
    const auto jpeg = c.Get("/api/render?" + query + "&format=jpeg&quality=60");
    ASSERT_TRUE(jpeg);
    EXPECT_EQ(jpeg->status, 200);
    EXPECT_EQ(jpeg->body.substr(0, 3), "\xff\xd8\xff");
  }
  const auto probe = c.Get("/api/probe?azimuth=30&elevation=20&size=96x80&c=48&r=40");
  ASSERT_TRUE(probe);
  EXPECT_EQ(probe->status, 200);
  EXPECT_NE(probe->body.find("\"inside\": true"), std::string::npos) << probe->body;
  EXPECT_NE(probe->body.find("\"units\": \"HU\""), std::string::npos) << probe->body;
}

// Clients learn the input's file name, never where it lies on the server.
TEST(Serve, NamesTheInputWithoutItsPath) {
  const fs::path dir = test::temp_dir("serve_name");
  const fs::path file = dir / "scan.nrrd";
  ASSERT_EQ(test::run("export phantom:24x20x16 -q -o " + file.string(), dir).status, 0);
  for (const std::string& given : {file.string(), (dir / "." / "scan.nrrd").string()}) {
    const Served s(given);
    auto c = s.client();
    const auto info = c.Get("/api/info");
    ASSERT_TRUE(info);
    EXPECT_NE(info->body.find("\"input\": \"scan.nrrd\""), std::string::npos) << info->body;
    EXPECT_EQ(info->body.find(dir.string()), std::string::npos) << info->body;
    const auto bad = c.Get("/api/render?crop=0,99,0,99,0,99");
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 400);
    EXPECT_EQ(bad->body.find(dir.string()), std::string::npos) << bad->body;
  }
  fs::remove_all(dir);
}

TEST(Serve, InfoPageAndNothingElse) {
  const Served s("phantom:40x30x20");
  auto c = s.client();
  const auto info = c.Get("/api/info");
  ASSERT_TRUE(info);
  EXPECT_EQ(info->status, 200);
  for (const char* field : {"\"dims\": [40, 30, 20]", "\"spacing\": [1, 1, 1]", "\"type\": \"int16\"", "\"range\": [",
                            "\"presets\": [", "\"frame\": \"LPS\""})
    EXPECT_NE(info->body.find(field), std::string::npos) << field << " in " << info->body;
  const auto page = c.Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->get_header_value("Content-Type").find("text/html"), std::string::npos);
  EXPECT_NE(page->body.find("viewer.js"), std::string::npos);
  for (const char* path : {"/viewer.js", "/viewer.css"}) {
    const auto r = c.Get(path);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200) << path;
  }
  for (const char* path : {"/index.html", "/web/viewer.js", "/../CMakeLists.txt", "/etc/passwd", "/api", "/api/x"}) {
    const auto r = c.Get(path);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 404) << path;
  }
  const auto post = c.Post("/api/render", "x", "text/plain");
  ASSERT_TRUE(post);
  EXPECT_GE(post->status, 400);
}

TEST(Serve, BadRequestsGetOneLineNamingTheParameter) {
  const Served s("phantom:32");
  auto c = s.client();
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"/api/render?zoom=-1", "zoom:"},
      {"/api/render?size=0x10", "size:"},
      {"/api/render?size=5000x100", "size: at most 4096x4096"},
      {"/api/render?azimuth=abc", "azimuth:"},
      {"/api/render?mode=max", "mode:"},
      {"/api/render?format=tiff", "format:"},
      {"/api/render?quality=0&format=jpeg", "quality:"},
      {"/api/render?crop=0,99,0,5,0,5", "crop:"},
      {"/api/render?window=10,0", "window:"},
      {"/api/render?preset=nope", "preset:"},
      {"/api/render?window=1,2&preset=bone", "mutually exclusive"},
      // The library's rules, companions included, in the request's spelling.
      {"/api/render?slab-offset=3", "slab-offset: needs a slab"},
      {"/api/render?distance=50", "distance: needs a perspective camera"},
      {"/api/render?perspective=30&pixel-size=1", "pixel-size: not for a perspective camera"},
      {"/api/render?perspective=30&zoom=fit", "zoom: 'fit' is not for a perspective camera"},
      {"/api/render?oversample=2", "oversample: needs trilinear sampling"},
      {"/api/render?sampling=trilinear&oversample=99", "oversample: must be in 1..64"},
      {"/api/render?crop=5,2,0,5,0,5", "crop: X0 must not exceed X1"},
      {"/api/render?crop=0,5,0,5,0,40", "crop: Z1 = 40 is outside the volume (indices 0..31)"},
      {"/api/render?preset=sepia", "preset: unknown 'sepia'"},
      {"/api/render?zoom=wide", "zoom: 'wide' is not a number"},
      {"/api/movie?fps=500", "fps: must be in 1..120"},
      {"/api/render?bogus=1", "unknown parameter 'bogus'"},
      {"/api/probe?c=1", "needs the pixel"},
      {"/api/movie?frames=0", "frames:"},
      {"/api/movie?format=avi", "format:"},
  };
  for (const auto& [path, what] : bad) {
    const auto r = c.Get(path);
    ASSERT_TRUE(r) << path;
    EXPECT_EQ(r->status, 400) << path;
    EXPECT_NE(r->body.find(what), std::string::npos) << path << ": " << r->body;
    EXPECT_EQ(r->body.find("--"), std::string::npos) << path << ": " << r->body;
    EXPECT_EQ(std::count(r->body.begin(), r->body.end(), '\n'), 1) << r->body;
  }
  const auto ok = c.Get("/api/render?size=8x8");  // still serving
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
}

TEST(Serve, NewerRequestOfAClientCancelsItsOlderRender) {
  const Served s("phantom:160 --engine superscalar");  // one thread, no skipping: a long render
  auto slow = std::async(std::launch::async, [&] {
    auto c = s.client();
    return c.Get("/api/render?size=4000x4000&zoom=4&client=page1&format=npy");
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  auto c = s.client();
  const auto other = c.Get("/api/render?size=16x16&client=page2");  // another client: not cancelled
  const auto newer = c.Get("/api/render?size=16x16&client=page1");
  ASSERT_TRUE(other);
  ASSERT_TRUE(newer);
  EXPECT_EQ(other->status, 200);
  EXPECT_EQ(newer->status, 200);
  const auto older = slow.get();
  ASSERT_TRUE(older);
  EXPECT_EQ(older->status, 409) << older->body.substr(0, 100);
}

TEST(Serve, MovieOfTheRotation) {
  const Served s("phantom:48");
  auto c = s.client();
  const auto gif = c.Get("/api/movie?size=40x32&frames=6&format=gif&elevation=20");
  ASSERT_TRUE(gif);
  ASSERT_EQ(gif->status, 200) << gif->body;
  EXPECT_EQ(gif->body.substr(0, 6), "GIF89a");
  EXPECT_NE(gif->get_header_value("Content-Disposition").find("mipcast-rotation.gif"), std::string::npos);
}

/// A socket connected to 127.0.0.1:port, or -1.
int connect_loopback(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(uint16_t(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0) return fd;
  close(fd);
  return -1;
}

/// Sends raw bytes on a new connection and returns what comes back before the server closes it (or 2 s pass).
std::string raw_exchange(int port, const std::string& bytes, bool wait_reply = true) {
  const int fd = connect_loopback(port);
  if (fd < 0) return "connect failed";
  (void)!write(fd, bytes.data(), bytes.size());
  std::string got;
  if (wait_reply) {
    timeval tv{2, 0};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    char buf[4096];
    for (ssize_t n; got.find("\r\n\r\n") == std::string::npos && (n = read(fd, buf, sizeof buf)) > 0;)
      got.append(buf, size_t(n));
  }
  close(fd);
  return got;
}

TEST(Serve, MalformedRequestsAndVanishingClientsCostNothing) {
  Served s("phantom:96 --engine superscalar");
  for (const std::string& junk :
       {std::string("GARBAGE\r\n\r\n"), std::string("GET /api/render?size=8x8 HTTP/9.9\r\n\r\n"),
        std::string("GET ") + std::string(20000, 'a') + " HTTP/1.1\r\n\r\n", std::string("\0\1\2\3\r\n\r\n", 8),
        std::string("GET /api/render?size=8x8%zz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"),
        std::string("POST /api/render HTTP/1.1\r\nContent-Length: 999999999\r\n\r\nxx")}) {
    const std::string reply = raw_exchange(s.port(), junk);
    if (!reply.empty()) {
      EXPECT_EQ(reply.find("HTTP/1.1 200"), std::string::npos) << junk.substr(0, 60) << ": " << reply;
    }
  }
  // Clients that ask for a long render and go away.
  for (int i = 0; i < 3; ++i)
    raw_exchange(s.port(), "GET /api/render?size=1200x1200&zoom=3&format=npy HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
                 false);
  auto c = s.client();
  const auto ok = c.Get("/api/render?size=16x16");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  EXPECT_EQ(s.stop(), 0);  // and a clean stop
}

TEST(Serve, OnLoopbackOnlyRequestsNamingThisMachine) {
  const Served s("phantom:16");
  for (const std::string host : {"127.0.0.1", "localhost", "[::1]", "LOCALHOST"}) {
    const std::string reply =
        raw_exchange(s.port(), "GET /api/info HTTP/1.1\r\nHost: " + host + ":" + std::to_string(s.port()) + "\r\n\r\n");
    EXPECT_EQ(reply.substr(0, reply.find("\r\n")), "HTTP/1.1 200 OK") << host;
  }
  for (const std::string host : {"evil.example", "127.0.0.1.evil.example", "10.0.0.1"}) {
    const std::string reply = raw_exchange(
        s.port(), "GET /api/render?size=8x8 HTTP/1.1\r\nHost: " + host + ":" + std::to_string(s.port()) + "\r\n\r\n");
    EXPECT_EQ(reply.substr(0, reply.find("\r\n")), "HTTP/1.1 403 Forbidden") << host;
  }
}

TEST(Serve, RapidRequestsOfOneClientRenderOnlyTheNewest) {
  Served s("phantom:128 --engine superscalar");
  std::vector<std::future<httplib::Result>> replies;
  for (int i = 0; i < 10; ++i) {
    replies.push_back(std::async(std::launch::async, [&, i] {
      auto c = s.client();
      return c.Get("/api/render?size=1500x1500&zoom=2&client=drag&azimuth=" + std::to_string(i * 5));
    }));
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  int done = 0, superseded = 0;
  for (auto& f : replies) {
    const auto r = f.get();
    ASSERT_TRUE(r);
    if (r->status == 200) ++done;
    if (r->status == 409) ++superseded;
  }
  EXPECT_EQ(done + superseded, 10);
  EXPECT_GE(superseded, 5) << done << " renders completed";
  EXPECT_GE(done, 1);
}

TEST(Serve, StopsOnSignalsLeavingNothingBehind) {
  Served s("phantom:48");
  auto c = s.client();
  ASSERT_TRUE(c.Get("/api/movie?size=32x32&frames=4&format=webm"));
  const std::string prefix = "mipcast-serve-" + std::to_string(s.pid());
  EXPECT_EQ(s.stop(), 0);
  for (const auto& e : fs::directory_iterator(fs::temp_directory_path()))
    EXPECT_EQ(e.path().filename().string().rfind(prefix, 0), std::string::npos) << e.path();
  for (const auto& e : fs::directory_iterator(s.dir()))
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
}

TEST(Serve, BadOptionsAndInputsExitWithOneLine) {
  const fs::path dir = test::temp_dir("serve_bad");
  for (const auto& [args, what] : std::vector<std::pair<std::string, std::string>>{
           {"serve phantom:16 --port 70000", "--port"},
           {"serve " + (dir / "missing.nii").string() + " --port 0", "missing.nii"},
           {"serve phantom:16 --threads -1 --port 0", "--threads"},
           {"serve phantom:16 --port 0 --ws-port 70000", "--ws-port"}}) {
    const test::RunResult r = test::run(args, dir);
    EXPECT_EQ(r.status, 1) << args;
    EXPECT_EQ(test::error_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(what), std::string::npos) << r.err;
  }
}

// ---- the WebSocket ----------------------------------------------------------------------------------------

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace asio = boost::asio;

/// A WebSocket connection to the server's /ws, with an Origin header if `origin` is given.
class WsClient {
 public:
  explicit WsClient(int port, const std::string& origin = "") {
    ws_.next_layer().connect({asio::ip::make_address("127.0.0.1"), uint16_t(port)});
    if (!origin.empty())
      ws_.set_option(websocket::stream_base::decorator(
          [origin](websocket::request_type& r) { r.set(beast::http::field::origin, origin); }));
    ws_.handshake("127.0.0.1:" + std::to_string(port), "/ws");
  }
  void send(const std::string& message, bool text = true) {
    ws_.text(text);
    ws_.write(asio::buffer(message));
  }
  struct Reply {
    nlohmann::json head;
    std::string body;
  };
  /// The next reply; throws when the connection ends.
  Reply receive() {
    beast::flat_buffer b;
    ws_.read(b);
    const std::string m = beast::buffers_to_string(b.data());
    const size_t nl = m.find('\n');
    EXPECT_NE(nl, std::string::npos) << m.substr(0, 100);
    return {nlohmann::json::parse(m.substr(0, nl)), nl == std::string::npos ? "" : m.substr(nl + 1)};
  }
  websocket::stream<asio::ip::tcp::socket>& stream() { return ws_; }

 private:
  asio::io_context ioc_;
  websocket::stream<asio::ip::tcp::socket> ws_{ioc_};
};

TEST(ServeWs, FramesAreTheImagesOfTheHttpApi) {
  const Served s("phantom:48");
  const int port = s.ws_port();
  ASSERT_GT(port, 0);
  WsClient ws(port);
  auto c = s.client();
  for (const std::string q : {"azimuth=30&elevation=20&size=64x48&format=png", "elevation=-70&mode=aip&format=npy",
                              "azimuth=10&slab=6&preset=bone&format=jpeg&quality=60", "size=20x30&window=0,100"}) {
    ws.send(q + "&id=r" + std::to_string(q.size()));
    const auto r = ws.receive();
    ASSERT_EQ(r.head.value("status", 0), 200) << q << ": " << r.head.dump();
    EXPECT_EQ(r.head.value("id", ""), "r" + std::to_string(q.size()));
    const auto http = c.Get("/api/render?" + q);
    ASSERT_TRUE(http);
    EXPECT_EQ(r.head.value("type", ""), http->get_header_value("Content-Type")) << q;
    EXPECT_EQ(r.head["headers"].value("X-Image-Size", ""), http->get_header_value("X-Image-Size")) << q;
    EXPECT_EQ(r.head["headers"].value("X-Window", ""), http->get_header_value("X-Window")) << q;
    EXPECT_TRUE(r.body == http->body) << q;
  }
}

TEST(ServeWs, BadMessagesGetAnErrorReplyAndTheConnectionStays) {
  const Served s("phantom:48");
  const int port = s.ws_port();
  WsClient ws(port);
  for (const auto& [message, what] :
       std::vector<std::pair<std::string, std::string>>{{"zoom=-1&id=a", "zoom"},
                                                        {"bogus=1&id=b", "unknown parameter 'bogus'"},
                                                        {"format=gif&id=c", "format"},
                                                        {"size=100000x2&id=d", "size"},
                                                        {"client=x&id=e", "unknown parameter 'client'"},
                                                        {"azimuth=%zz&id=f", "azimuth"},
                                                        {"window=1,2&preset=bone&id=g", "mutually exclusive"},
                                                        {std::string("\x01\x02=\x03&id=h", 9), "unknown parameter"}}) {
    ws.send(message);
    const auto r = ws.receive();
    EXPECT_EQ(r.head.value("status", 0), 400) << message;
    EXPECT_EQ(r.head.value("id", ""), message.substr(message.rfind('=') + 1)) << message;
    EXPECT_NE(r.head.value("error", "").find(what), std::string::npos) << message << ": " << r.head.dump();
    EXPECT_TRUE(r.body.empty());
  }
  ws.send("size=8x8", false);  // binary
  auto r = ws.receive();
  EXPECT_EQ(r.head.value("status", 0), 400);
  EXPECT_NE(r.head.value("error", "").find("text message"), std::string::npos) << r.head.dump();
  ws.send("size=8x8&id=ok");
  r = ws.receive();
  EXPECT_EQ(r.head.value("status", 0), 200) << r.head.dump();
  // A message over the limit ends the connection (close code 1009); the server serves on.
  ws.send(std::string(70000, 'a'));
  EXPECT_THROW(ws.receive(), beast::system_error);
  WsClient again(port);
  again.send("size=8x8&id=next");
  EXPECT_EQ(again.receive().head.value("status", 0), 200);
}

TEST(ServeWs, UpgradesOnlyGetOfWsFromTheViewersPage) {
  const Served s("phantom:16");
  const int port = s.ws_port();
  const std::string upgrade =
      "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
      "Sec-WebSocket-Version: 13\r\n";
  const std::string page = "http://127.0.0.1:" + std::to_string(s.port());
  auto status = [&](const std::string& request) {
    const std::string reply = raw_exchange(port, request);
    return reply.substr(0, reply.find("\r\n"));
  };
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\n" + upgrade + "Origin: " + page + "\r\n\r\n"),
            "HTTP/1.1 101 Switching Protocols");
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\n" + upgrade + "\r\n"), "HTTP/1.1 101 Switching Protocols");
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\n" + upgrade +
                   "Origin: http://evil.example:" + std::to_string(s.port()) + "\r\n\r\n"),
            "HTTP/1.1 403 Forbidden");
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\n" + upgrade + "Origin: http://127.0.0.1:1\r\n\r\n"),
            "HTTP/1.1 403 Forbidden");
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"), "HTTP/1.1 426 Upgrade Required");
  EXPECT_EQ(status("GET /../etc/passwd HTTP/1.1\r\nHost: 127.0.0.1\r\n" + upgrade + "\r\n"), "HTTP/1.1 404 Not Found");
  EXPECT_EQ(status("GET /ws?x=1 HTTP/1.1\r\nHost: 127.0.0.1\r\n" + upgrade + "\r\n"), "HTTP/1.1 404 Not Found");
  // A page of another site whose name was rebound to 127.0.0.1: Host and Origin agree, the name is not this machine's.
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\nHost: evil.example:" + std::to_string(port) + "\r\n" + upgrade +
                   "Origin: http://evil.example:" + std::to_string(s.port()) + "\r\n\r\n"),
            "HTTP/1.1 403 Forbidden");
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\nHost: LocalHost:" + std::to_string(port) + "\r\n" + upgrade +
                   "Origin: http://LocalHost:" + std::to_string(s.port()) + "\r\n\r\n"),
            "HTTP/1.1 101 Switching Protocols");
  EXPECT_EQ(status("GARBAGE\r\n\r\n"), "HTTP/1.1 400 Bad Request");
  EXPECT_EQ(status("GET /ws HTTP/1.1\r\n" + std::string(20000, 'x') + "\r\n\r\n"), "HTTP/1.1 400 Bad Request");
  WsClient still(port);
  still.send("size=8x8");
  EXPECT_EQ(still.receive().head.value("status", 0), 200);
}

TEST(ServeWs, TheNewestRequestWinsAndAVanishedClientCostsNothing) {
  Served s("phantom:128 --engine superscalar");  // one thread, no skipping: long renders
  const int port = s.ws_port();
  {
    WsClient ws(port);
    for (int i = 1; i <= 5; ++i)
      ws.send("size=1500x1500&zoom=2&format=npy&azimuth=" + std::to_string(i) + "&id=" + std::to_string(i));
    ws.send("size=16x16&id=last");
    std::vector<std::string> ids;
    while (ids.empty() || ids.back() != "last") ids.push_back(ws.receive().head.value("id", ""));
    // The first may finish before the others arrive; those in between are superseded and get no reply.
    EXPECT_LE(ids.size(), 2u) << testing::PrintToString(ids);
    if (ids.size() == 2) {
      EXPECT_EQ(ids.front(), "1");
    }
  }
  {
    // A moving frame being rendered finishes when the next moving frame is asked for; the one pending between
    // them is superseded; a lossless request supersedes a moving frame being rendered.
    WsClient ws(port);
    const std::string heavy = "size=4000x4000&zoom=3&elevation=30&format=jpeg&quality=50&azimuth=";
    ws.send(heavy + "1&id=1");
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    ws.send(heavy + "2&id=2");
    ws.send(heavy + "3&id=3");
    EXPECT_EQ(ws.receive().head.value("id", ""), "1");
    EXPECT_EQ(ws.receive().head.value("id", ""), "3");
    ws.send(heavy + "4&id=4");
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    ws.send("size=16x16&format=png&id=5");
    EXPECT_EQ(ws.receive().head.value("id", ""), "5");
  }
  // Clients that ask for a long render and go away: their renders are cancelled.
  for (int i = 0; i < 3; ++i) {
    WsClient gone(port);
    gone.send("size=3000x3000&zoom=4&format=npy");
    gone.stream().next_layer().close();
  }
  auto c = s.client();
  const auto ok = c.Get("/api/render?size=16x16");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  EXPECT_EQ(s.stop(), 0);
}

/// The reply to `q` on `ws` as "WxH SCALE QUALITY" (its type first with `type`).
std::string frame_reply(WsClient& ws, const std::string& q, bool type = false) {
  ws.send(q);
  const auto r = ws.receive();
  EXPECT_EQ(r.head.value("status", 0), 200) << q << ": " << r.head.dump();
  const auto& h = r.head["headers"];
  return (type ? r.head.value("type", "") + " " : "") + h.value("X-Image-Size", "") + " " + h.value("X-Scale", "") +
         " " + h.value("X-Quality", "-");
}

TEST(ServeWs, MovingFramesAdaptTheirResolutionAndQualityToTheBudget) {
  const Served s("phantom:64");
  WsClient ws(s.ws_port());
  auto frame = [&](const std::string& q) { return frame_reply(ws, q); };
  const std::string moving = "azimuth=20&size=200x120&format=jpeg&quality=80";
  EXPECT_EQ(frame(moving + "&budget=10000"), "200x120 1 90");  // nothing measured: full size; well in budget: +10
  // A budget no frame meets: the cheapest of 1/2 and 1/4 of the pixels per axis by the estimate (1/4), the quality
  // 30 less.
  EXPECT_EQ(frame(moving + "&budget=0.0001"), "50x30 4 50");
  EXPECT_EQ(frame(moving), "200x120 1 80");  // no budget: as asked
  // Lossless frames are never reduced; a bad budget is a one-line error naming it.
  EXPECT_EQ(frame("azimuth=20&size=200x120&format=png&budget=0.0001"), "200x120 1 -");
  for (const std::string bad : {"0", "-3", "abc", "1e9", "-1&mode=vrt&tf=ct-bone"}) {
    ws.send(moving + "&budget=" + bad);
    const auto r = ws.receive();
    EXPECT_EQ(r.head.value("status", 0), 400) << bad;
    EXPECT_EQ(r.head.value("error", "").rfind("budget: ", 0), 0u) << r.head.dump();
  }
  // Reduced moving frames (from the volume reduced by their scale, once made in the background: each mode's copy is
  // waited for, up to 30 s, as a slow build such as a sanitizer's makes them late) of every kind of view.
  const auto reduced = [](const std::string& got) { return got == "100x60 2 50" || got == "50x30 4 50"; };
  for (const std::string mode : {"", "&mode=minip", "&mode=aip"}) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (!reduced(frame(moving + mode + "&budget=0.0001")) && std::chrono::steady_clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  for (const std::string v : {"", "&mode=minip", "&mode=aip", "&crop=3,40,0,63,10,61", "&perspective=40",
                              "&zoom=fit&elevation=30", "&slab=10&slab-offset=3", "&sampling=trilinear"})
    for (int i = 0; i < 3; ++i) {
      const std::string got = frame(moving + v + "&budget=0.0001");
      EXPECT_TRUE(reduced(got)) << v << ": " << got;
    }
  // The server's own times are in each reply.
  ws.send("size=8x8");
  const auto r = ws.receive();
  for (const char* stage : {"wait", "answer", "hold"}) EXPECT_GE(r.head["timing"].value(stage, -1.0), 0) << stage;
  // Over HTTP a client's frames adapt the same way.
  auto c = s.client();
  const auto a = c.Get("/api/render?" + moving + "&budget=0.0001&client=x");
  const auto b = c.Get("/api/render?" + moving + "&budget=0.0001&client=x");
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->get_header_value("X-Image-Size"), "200x120");
  EXPECT_EQ(b->get_header_value("X-Image-Size"), "50x30");
}

TEST(ServeWs, ASlowClientGetsFewerFramesNotAQueue) {
  const Served s("phantom:64");
  WsClient ws(s.ws_port());
  // 8 MiB replies, asked for faster than a client that does not read can take them.
  const int n = 40;
  for (int i = 1; i <= n; ++i) {
    ws.send("size=2048x2048&format=npy&azimuth=" + std::to_string(i) + "&id=" + std::to_string(i));
    std::this_thread::sleep_for(std::chrono::milliseconds(25));
  }
  std::vector<std::string> ids;
  while (ids.empty() || ids.back() != std::to_string(n)) ids.push_back(ws.receive().head.value("id", ""));
  // Those in the socket's buffers, the one being written, the one made meanwhile, and the newest.
  EXPECT_LE(ids.size(), 6u) << testing::PrintToString(ids);
}

TEST(ServeWs, AStopSendsCloseFrames) {
  Served s("phantom:16");
  WsClient ws(s.ws_port());
  ws.send("size=8x8");
  EXPECT_EQ(ws.receive().head.value("status", 0), 200);
  std::promise<beast::error_code> closed;
  std::thread reader([&] {
    beast::flat_buffer b;
    beast::error_code ec;
    ws.stream().read(b, ec);
    closed.set_value(ec);
  });
  EXPECT_EQ(s.stop(), 0);
  EXPECT_EQ(closed.get_future().get(), websocket::error::closed);
  reader.join();
  EXPECT_EQ(ws.stream().reason().code, websocket::close_code::going_away);
}

TEST(ServeWs, OnThePortAskedForOrOneLineWhyNot) {
  int free_port = 0;
  {
    asio::io_context ioc;
    asio::ip::tcp::acceptor a(ioc, {asio::ip::make_address("127.0.0.1"), 0});
    free_port = a.local_endpoint().port();
  }
  const Served s("phantom:16 --ws-port " + std::to_string(free_port));
  EXPECT_EQ(s.ws_port(), free_port);
  WsClient ws(free_port);
  ws.send("size=8x8");
  EXPECT_EQ(ws.receive().head.value("status", 0), 200);
  // The port taken (by the first server's HTTP listener).
  const test::RunResult r =
      test::run("serve phantom:16 --port 0 --ws-port " + std::to_string(s.port()), test::temp_dir("serve_ws_port"));
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(test::error_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("--ws-port"), std::string::npos) << r.err;
}

TEST(ServeWs, BoundedConnectionsAndACleanStopWithThemOpen) {
  Served s("phantom:16");
  const int port = s.ws_port();
  std::vector<std::unique_ptr<WsClient>> open;
  for (int i = 0; i < 8; ++i) open.push_back(std::make_unique<WsClient>(port));
  EXPECT_THROW(WsClient{port}, beast::system_error);  // answered 503
  const std::string reply =
      raw_exchange(port,
                   "GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n");
  EXPECT_EQ(reply.substr(0, reply.find("\r\n")), "HTTP/1.1 503 Service Unavailable");
  // Connections that never finish their upgrade: 16 are held (10 s at most), further ones closed at once.
  std::vector<int> idle;
  for (int i = 0; i < 24; ++i) {
    idle.push_back(connect_loopback(port));
    ASSERT_GE(idle.back(), 0);
  }
  int closed = 0;
  for (int fd : idle) {
    timeval tv{0, 100000};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    char c;
    if (read(fd, &c, 1) == 0) ++closed;  // closed by the server (else: the read timed out)
    close(fd);
  }
  EXPECT_EQ(closed, 24 - 16);
  open.front()->stream().close(websocket::close_code::normal);
  open.erase(open.begin());
  bool in = false;  // the closed connection's place is free once the server has ended it
  for (int i = 0; i < 40 && !in; ++i) {
    try {
      open.push_back(std::make_unique<WsClient>(port));
      in = true;
    } catch (const beast::system_error&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  EXPECT_TRUE(in);
  open.back()->send("size=8x8");
  EXPECT_EQ(open.back()->receive().head.value("status", 0), 200);
  EXPECT_EQ(s.stop(), 0);
}

TEST(Serve, BrickFileTruncatedWhileServedGivesErrorRepliesAndServesOn) {
  // Without the mapping watch (docs/robustness.md, "Files that change while mapped") the first render after the
  // truncation ends the server with SIGBUS.
  const fs::path dir = test::temp_dir("serve_truncated");
  const fs::path path = dir / "v.mipc";
  const test::RunResult b = test::run("brick phantom:64x56x48 -q -o " + path.string(), dir);
  ASSERT_EQ(b.status, 0) << b.err;
  Served s(path.string());
  auto c = s.client();
  const auto ok = c.Get("/api/render?azimuth=10&size=32x32");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  for (off_t to : {off_t(fs::file_size(path) / 2), off_t(0)}) {
    ASSERT_EQ(::truncate(path.c_str(), to), 0);
    for (const char* query : {"azimuth=20&size=32x32", "azimuth=30&size=40x40&format=npy", "azimuth=40&mode=aip"}) {
      SCOPED_TRACE(query);
      const auto bad = c.Get(std::string("/api/render?") + query);
      ASSERT_TRUE(bad) << "no reply: the server is gone";
      EXPECT_GE(bad->status, 400);
      // Named as clients see it: the file name, not its path on the server.
      EXPECT_EQ(bad->body.rfind(path.filename().string() + ": changed while in use", 0), 0u) << bad->body;
      EXPECT_EQ(bad->body.find(path.parent_path().string()), std::string::npos) << bad->body;
    }
    const auto probe = c.Get("/api/probe?azimuth=50&size=32x32&c=3&r=3");
    ASSERT_TRUE(probe);
    EXPECT_GE(probe->status, 400);
    const auto info = c.Get("/api/info");
    ASSERT_TRUE(info);
    EXPECT_EQ(info->status, 200);
    EXPECT_EQ(nlohmann::json::parse(info->body)["dims"][0], 64);
  }
  EXPECT_EQ(waitpid(s.pid(), nullptr, WNOHANG), 0);  // still running
  EXPECT_EQ(s.stop(), 0);
}

TEST(Serve, DepthEnhancedModesAnswerWhatTheRenderCommandWrites) {
  const Served s("phantom:64x56x48 --spacing 0.8,0.8,1");
  auto c = s.client();
  const std::pair<std::string, std::string> cases[] = {{"mode=dmip&depth-cue=0.6", "--mode dmip --depth-cue 0.6"},
                                                       {"mode=lmip&threshold=140", "--mode lmip --threshold 140"},
                                                       {"mode=mida&mida-gamma=0.3", "--mode mida --mida-gamma 0.3"},
                                                       {"mode=mida&tf=ct-angio", "--mode mida --tf ct-angio"}};
  for (const auto& [query, flags] : cases) {
    const std::string view = "&azimuth=30&elevation=20&size=80x64";
    const auto png = c.Get("/api/render?" + query + view + "&format=png");
    const auto npy = c.Get("/api/render?" + query + view + "&format=npy");
    ASSERT_TRUE(png && npy);
    ASSERT_EQ(png->status, 200) << png->body;
    ASSERT_EQ(npy->status, 200) << npy->body;
    const fs::path out = s.dir() / "m.png", values = s.dir() / "m.npy";
    const test::RunResult r =
        test::run("render phantom:64x56x48 --spacing 0.8,0.8,1 " + flags +
                      " --azimuth 30 --elevation 20 --size 80x64 -o " + out.string() + " --values " + values.string(),
                  s.dir());
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_TRUE(png->body == slurp_file(out)) << query << ": PNG bytes differ";
    EXPECT_TRUE(npy->body == slurp_file(values)) << query << ": npy bytes differ";
  }
  for (const char* bad : {"mode=dmip&depth-cue=7", "mode=lmip&threshold=x", "mode=mida&mida-gamma=-3"}) {
    const auto e = c.Get(std::string("/api/render?size=16&") + bad);
    ASSERT_TRUE(e);
    EXPECT_EQ(e->status, 400) << bad;
    EXPECT_EQ(e->body.find('\n'), e->body.size() - (e->body.ends_with("\n") ? 1 : 0)) << e->body;
  }
}

// DMIP and LMIP pixels each come from one sample: their depth display answers the bytes of `render --depth`, and a
// pick reports that sample's value and depth; a MIDA movie is in colour.
TEST(Serve, DepthEnhancedModesPickShowDepthAndMakeMovies) {
  const Served s("phantom:64x56x48 --spacing 0.8,0.8,1");
  auto c = s.client();
  for (const auto& [query, flags] :
       {std::pair<std::string, std::string>{"mode=dmip", "--mode dmip"},
        std::pair<std::string, std::string>{"mode=lmip&threshold=140", "--mode lmip --threshold 140"}}) {
    const std::string view = query + "&azimuth=30&elevation=20&size=80x64";
    const auto npy = c.Get("/api/render?" + view + "&display=depth&format=npy");
    const auto png = c.Get("/api/render?" + view + "&display=depth&format=png");
    ASSERT_TRUE(npy && png);
    ASSERT_EQ(npy->status, 200) << npy->body;
    ASSERT_EQ(png->status, 200) << png->body;
    EXPECT_FALSE(png->get_header_value("X-Depth-Range").empty());
    const fs::path out = s.dir() / "m.png", values = s.dir() / "m.npy", depths = s.dir() / "d.npy";
    const test::RunResult r = test::run("render phantom:64x56x48 --spacing 0.8,0.8,1 " + flags +
                                            " --azimuth 30 --elevation 20 --size 80x64 -o " + out.string() +
                                            " --values " + values.string() + " --depth " + depths.string(),
                                        s.dir());
    ASSERT_EQ(r.status, 0) << r.err;
    const std::string d = slurp_file(depths), v = slurp_file(values);
    EXPECT_TRUE(npy->body == d) << query << ": depth bytes differ";
    int hits = 0;
    for (const auto& [x, y] : std::vector<std::pair<int, int>>{{40, 32}, {30, 20}, {50, 40}}) {
      const auto p = c.Get("/api/pick?" + view + "&x=" + std::to_string(x) + "&y=" + std::to_string(y));
      ASSERT_TRUE(p);
      ASSERT_EQ(p->status, 200) << p->body;
      const auto j = nlohmann::json::parse(p->body);
      const size_t at = size_t(y) * 80 + size_t(x);
      float depth = 0;
      std::memcpy(&depth, d.data() + d.size() - 80 * 64 * 4 + 4 * at, 4);
      if (!std::isfinite(depth)) continue;
      ++hits;
      int16_t raw = 0;
      std::memcpy(&raw, v.data() + v.size() - 80 * 64 * 2 + 2 * at, 2);
      EXPECT_EQ(j["value"].get<int>(), raw) << query;
      EXPECT_EQ(float(j["depth"].get<double>()), depth) << query;
    }
    EXPECT_GE(hits, 2) << query;
  }
  const auto e = c.Get("/api/render?mode=mida&display=depth&size=16");
  ASSERT_TRUE(e);
  EXPECT_EQ(e->status, 400);
  const auto grey = c.Get("/api/movie?mode=mip&frames=2&size=32x24&format=gif");
  const auto mida = c.Get("/api/movie?mode=mida&tf=ct-angio&frames=2&size=32x24&format=gif");
  ASSERT_TRUE(grey && mida);
  ASSERT_EQ(mida->status, 200) << mida->body;
  EXPECT_EQ(mida->body.substr(0, 6), "GIF89a");
  EXPECT_NE(mida->body, grey->body);
}

TEST(Serve, VolumeRenderingAnswersWhatTheRenderCommandWritesAndTakesPresetsOnly) {
  const Served s("phantom:64x56x48 --spacing 0.8,0.8,1");
  auto c = s.client();
  const std::string query = "mode=vrt&tf=ct-angio&tf-shift=-50&azimuth=30&elevation=20&size=80x64";
  const std::string flags = "--mode vrt --tf ct-angio --tf-shift -50 --azimuth 30 --elevation 20 --size 80x64";
  const auto png = c.Get("/api/render?" + query + "&format=png");
  const auto npy = c.Get("/api/render?" + query + "&format=npy");
  const auto jpeg = c.Get("/api/render?" + query + "&format=jpeg");
  ASSERT_TRUE(png && npy && jpeg);
  ASSERT_EQ(png->status, 200) << png->body;
  ASSERT_EQ(npy->status, 200) << npy->body;
  ASSERT_EQ(jpeg->status, 200) << jpeg->body;
  const fs::path out = s.dir() / "v.png", values = s.dir() / "v.npy";
  const test::RunResult r = test::run(
      "render phantom:64x56x48 --spacing 0.8,0.8,1 " + flags + " -o " + out.string() + " --values " + values.string(),
      s.dir());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(png->body == slurp_file(out)) << "PNG bytes differ";
  EXPECT_TRUE(npy->body == slurp_file(values)) << "npy bytes differ";
  EXPECT_EQ(jpeg->body.substr(0, 3), "\xff\xd8\xff");
  for (const char* bad : {"tf=/etc/hostname.json", "tf=x.json", "tf-scale=-1", "shading=sometimes"}) {
    const auto e = c.Get(std::string("/api/render?mode=vrt&size=16&") + bad);
    ASSERT_TRUE(e);
    EXPECT_EQ(e->status, 400) << bad;
    EXPECT_EQ(e->body.find('\n'), e->body.size() - (e->body.ends_with("\n") ? 1 : 0)) << e->body;
  }
  const auto e = c.Get("/api/render?mode=vrt&tf=x.json");
  ASSERT_TRUE(e);
  EXPECT_NE(e->body.find("tf: unknown preset 'x.json'"), std::string::npos) << e->body;
}

/// The parameters of a query ("a=1&b=2").
std::map<std::string, std::string> query_params(const std::string& query) {
  std::map<std::string, std::string> m;
  std::istringstream in(query);
  for (std::string kv; std::getline(in, kv, '&');) m[kv.substr(0, kv.find('='))] = kv.substr(kv.find('=') + 1);
  return m;
}

/// The data of a .npy file (after its version 1 header).
std::string npy_data(const std::string& npy) {
  if (npy.size() < 10) return "";
  const size_t header = size_t(uint8_t(npy[8])) | size_t(uint8_t(npy[9])) << 8;
  return npy.substr(10 + header);
}

/// `count` float32 values of a .npy file from element `at`.
float npy_float(const std::string& npy, size_t at) {
  float v = 0;
  const std::string d = npy_data(npy);
  if (d.size() >= 4 * (at + 1)) std::memcpy(&v, d.data() + 4 * at, 4);
  return v;
}

/// Expects a one-line error naming `what`, with a status other than 200.
void expect_error(const httplib::Result& r, const std::string& what, const std::string& context) {
  ASSERT_TRUE(r) << context;
  EXPECT_EQ(r->status, 400) << context << ": " << r->body;
  EXPECT_EQ(r->body.rfind(what, 0), 0u) << context << ": " << r->body;
  EXPECT_EQ(std::count(r->body.begin(), r->body.end(), '\n'), 1) << context << ": " << r->body;
}

TEST(Serve, VolumeRenderingTakesATransferFunctionInTheRequest) {
  const Served s("phantom:48x40x36 --spacing 0.9,0.9,1.1");
  // An edited preset, as a file the command reads and as the request's tf-json.
  ASSERT_EQ(test::run("tf ct-angio -o " + (s.dir() / "a.json").string() + " -q", s.dir()).status, 0);
  std::string json = slurp_file(s.dir() / "a.json");
  nlohmann::json edit = nlohmann::json::parse(json);
  edit["opacity"][2][1] = 0.3;
  edit["color"][1] = {150, 0.9, 0.2, 0.1};
  json = edit.dump();
  std::ofstream(s.dir() / "e.json") << json;
  const std::string view = "mode=vrt&azimuth=25&elevation=15&size=64x56&tf-shift=-20&tf-scale=1.2&shading=off";
  const std::string query = view + "&tf-json=" + httplib::detail::encode_query_param(json);
  auto c = s.client();
  const auto png = c.Get("/api/render?" + query + "&format=png");
  ASSERT_TRUE(png);
  ASSERT_EQ(png->status, 200) << png->body;
  const fs::path out = s.dir() / "e.png";
  const test::RunResult r = test::run(
      "render phantom:48x40x36 --spacing 0.9,0.9,1.1 --mode vrt --azimuth 25 "
      "--elevation 15 --size 64x56 --tf-shift -20 --tf-scale 1.2 --shading off --tf " +
          (s.dir() / "e.json").string() + " -o " + out.string() + " -q",
      s.dir());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(png->body == slurp_file(out)) << "PNG bytes differ from mipcast render --tf FILE";
  const auto preset = c.Get("/api/render?" + view + "&tf=ct-angio&format=png");
  ASSERT_TRUE(preset);
  EXPECT_FALSE(preset->body == png->body) << "the edit changes the image";
  // The WebSocket takes it too: the same bytes.
  WsClient ws(s.ws_port());
  ws.send(query + "&format=png&id=t");
  const auto m = ws.receive();
  ASSERT_EQ(m.head.value("status", 0), 200) << m.head.dump();
  EXPECT_TRUE(m.body == png->body);
  // Bad functions: one line naming tf-json, over HTTP and the WebSocket.
  nlohmann::json unsorted = edit;
  unsorted["opacity"][1][0] = -5000;
  for (const std::string& bad :
       {std::string("{"), std::string("[1, 2]"), std::string("{}"), unsorted.dump(), std::string(9000, ' ')}) {
    const std::string q = "mode=vrt&size=16&tf-json=" + httplib::detail::encode_query_param(bad);
    if (bad.size() < 8000)
      expect_error(c.Get("/api/render?" + q), "tf-json: ", bad.substr(0, 40));
    else  // over HTTP the request line's limit (8 KiB) comes first
      EXPECT_EQ(c.Get("/api/render?" + q)->status, 414);
    ws.send(q + "&id=b");
    const auto e = ws.receive();
    EXPECT_EQ(e.head.value("status", 0), 400);
    EXPECT_EQ(e.head.value("error", "").rfind("tf-json: ", 0), 0u) << e.head.dump();
  }
  expect_error(c.Get("/api/render?mode=vrt&tf=ct-bone&tf-json=" + httplib::detail::encode_query_param(json)),
               "tf and tf-json are mutually exclusive", "both");
  expect_error(c.Get("/api/render?mode=mip&tf-json=%7B"), "tf-json: ", "checked in every mode");
  // A volume rendering movie is in colour, from the same function.
  const auto movie = c.Get("/api/movie?" + query + "&frames=3&format=gif");
  ASSERT_TRUE(movie);
  ASSERT_EQ(movie->status, 200) << movie->body;
  EXPECT_EQ(movie->body.substr(0, 6), "GIF89a");
  const auto grey = c.Get("/api/movie?azimuth=25&elevation=15&size=64x56&frames=3&format=gif");
  ASSERT_TRUE(grey);
  EXPECT_FALSE(grey->body == movie->body);
}

TEST(Serve, TransferFunctionFilesAreWhatTheTfCommandWrites) {
  const Served s("phantom:16");
  auto c = s.client();
  ASSERT_EQ(test::run("tf ct-bone -o " + (s.dir() / "b.json").string() + " -q", s.dir()).status, 0);
  const auto b = c.Get("/api/tf?tf=ct-bone");
  ASSERT_TRUE(b);
  ASSERT_EQ(b->status, 200) << b->body;
  EXPECT_EQ(b->body, slurp_file(s.dir() / "b.json"));
  EXPECT_NE(b->get_header_value("Content-Disposition").find("ct-bone.json"), std::string::npos);
  // Moved: every point by c + (v - c) * scale + shift, c the midpoint of the opacity curve's ends.
  const auto m = c.Get("/api/tf?tf=ct-bone&tf-shift=100&tf-scale=0.5");
  ASSERT_TRUE(m);
  ASSERT_EQ(m->status, 200) << m->body;
  const auto j0 = nlohmann::json::parse(b->body), j1 = nlohmann::json::parse(m->body);
  const double c0 = (j0["opacity"].front()[0].get<double>() + j0["opacity"].back()[0].get<double>()) / 2;
  ASSERT_EQ(j0["opacity"].size(), j1["opacity"].size());
  for (size_t i = 0; i < j0["opacity"].size(); ++i) {
    EXPECT_NEAR(j1["opacity"][i][0].get<double>(), c0 + (j0["opacity"][i][0].get<double>() - c0) * 0.5 + 100, 1e-9);
    EXPECT_EQ(j1["opacity"][i][1], j0["opacity"][i][1]);
  }
  // A function of the request's comes back in the command's form.
  const auto back = c.Get("/api/tf?tf-json=" + httplib::detail::encode_query_param(j0.dump()));
  ASSERT_TRUE(back);
  EXPECT_EQ(back->body, b->body);
  expect_error(c.Get("/api/tf"), "tf: ", "no function");
  expect_error(c.Get("/api/tf?tf=sepia"), "tf: unknown preset", "unknown preset");
  expect_error(c.Get("/api/tf?tf=ct-bone&size=8"), "unknown parameter 'size'", "a view parameter");
  expect_error(c.Get("/api/tf?tf=ct-bone&tf-scale=0"), "tf-scale: ", "scale");
  expect_error(c.Get("/api/tf?tf-json=%7B%22opacity%22%3A1%7D"), "tf-json: ", "malformed");
  // /api/info names the presets and the modes.
  const auto info = nlohmann::json::parse(c.Get("/api/info")->body);
  EXPECT_EQ(info["modes"], nlohmann::json({"mip", "minip", "aip", "vrt", "dmip", "lmip", "mida"}));
  EXPECT_EQ(info["tf_presets"][0]["name"], "ct-bone");
  EXPECT_EQ(info["tf_presets"].size(), transfer_function_presets().size());
  EXPECT_EQ(info["tf_default"], "ct-bone");
}

TEST(Serve, HistogramCountsEachVoxelOnceByPhysicalValue) {
  const Served s("phantom:40x34x29");
  auto c = s.client();
  const Volume vol = make_phantom({40, 34, 29});
  const VolumeInfo v = volume_info(vol);
  for (const int bins : {1, 7, 256}) {
    const auto r = c.Get("/api/histogram?bins=" + std::to_string(bins));
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const auto h = nlohmann::json::parse(r->body);
    EXPECT_EQ(h["range"][0].get<double>(), v.min_physical());
    EXPECT_EQ(h["range"][1].get<double>(), v.max_physical());
    std::vector<uint64_t> want(size_t(bins), 0);
    const double lo = v.min_physical(), hi = v.max_physical();
    for (const uint16_t raw : vol.raw) {
      const double x = v.map.physical(int32_t(raw) - v.bias());
      ++want[std::min(size_t(bins) - 1, size_t((x - lo) / (hi - lo) * bins))];
    }
    EXPECT_EQ(h["counts"].get<std::vector<uint64_t>>(), want) << bins;
  }
  for (const std::string bad : {"0", "5000", "2.5", "x"})
    expect_error(c.Get("/api/histogram?bins=" + bad), "bins: ", bad);
  expect_error(c.Get("/api/histogram?size=8"), "unknown parameter 'size'", "size");
}

TEST(Serve, PickGivesTheValueAndPositionOfThePixelsSample) {
  const std::string input = "phantom:56x48x40 --spacing 0.8,0.9,1.25";
  const Served s(input);
  auto c = s.client();
  for (const std::string view :
       {"azimuth=30&elevation=20&size=72x64", "azimuth=-60&elevation=-35&size=64x64&mode=minip",
        "azimuth=10&elevation=5&size=64x64&perspective=40", "azimuth=0&size=64x64&zoom=1.5"}) {
    SCOPED_TRACE(view);
    // The image's values and depths, as the render command writes them.
    const auto params = query_params(view);
    std::string flags;
    for (const auto& [k, v] : params) flags += " --" + k + " " + v;
    const fs::path values = s.dir() / "p.npy", depth = s.dir() / "d.npy";
    const test::RunResult r = test::run("render " + input + flags + " -o " + (s.dir() / "p.png").string() +
                                            " --values " + values.string() + " --depth " + depth.string() + " -q",
                                        s.dir());
    ASSERT_EQ(r.status, 0) << r.err;
    const std::string npy = npy_data(slurp_file(values)), depths = slurp_file(depth);
    const int width = std::stoi(params.at("size"));
    const Camera cam = make_camera(std::stod(params.at("azimuth")),
                                   params.count("elevation") ? std::stod(params.at("elevation")) : 0.0);
    int hits = 0;
    for (const auto& [x, y] : std::vector<std::pair<int, int>>{{width / 2, 30}, {20, 22}, {40, 41}, {1, 1}}) {
      const auto p = c.Get("/api/pick?" + view + "&x=" + std::to_string(x) + "&y=" + std::to_string(y));
      ASSERT_TRUE(p);
      ASSERT_EQ(p->status, 200) << p->body;
      const auto j = nlohmann::json::parse(p->body);
      const size_t at = size_t(y) * size_t(width) + size_t(x);
      const float d = npy_float(depths, at);
      ASSERT_EQ(j["hit"].get<bool>(), std::isfinite(d)) << p->body;
      if (!std::isfinite(d)) continue;
      ++hits;
      int16_t raw = 0;
      std::memcpy(&raw, npy.data() + 2 * at, 2);
      EXPECT_EQ(j["value"].get<int>(), raw);
      EXPECT_EQ(float(j["depth"].get<double>()), d);
      // The position: inside the volume, and where a slab 1 mm thick about it along the view shows the same value
      // (its sample is in the slab, and no sample of the slab exceeds the ray's extreme).
      const std::vector<double> pos = j["position"], idx = j["index"];
      double along = 0;
      for (int a = 0; a < 3; ++a) {
        along += pos[size_t(a)] * cam.f[size_t(a)];
        EXPECT_GT(idx[size_t(a)], -1e-3);
      }
      EXPECT_LT(idx[0], 55 + 1e-3);
      EXPECT_LT(idx[1], 47 + 1e-3);
      EXPECT_LT(idx[2], 39 + 1e-3);
      std::ostringstream slab;
      slab << std::setprecision(10) << "&slab=1&slab-offset=" << along << "&x=" << x << "&y=" << y;
      const auto q = c.Get("/api/pick?" + view + slab.str());
      ASSERT_TRUE(q);
      ASSERT_EQ(q->status, 200) << q->body;
      EXPECT_EQ(nlohmann::json::parse(q->body).value("value", -99999), raw) << q->body;
      // A cell sample lies on a voxel plane: one index is whole.
      double whole = 1;
      for (const double i : idx) whole = std::min(whole, std::abs(i - std::round(i)));
      EXPECT_LT(whole, 1e-3) << p->body;
    }
    EXPECT_GE(hits, 2);
  }
  // Bad picks: one line naming the parameter.
  expect_error(c.Get("/api/pick?size=32x24&x=32&y=3"), "x: must be an integer in 0..31", "x beyond");
  expect_error(c.Get("/api/pick?size=32x24&x=3&y=-1"), "y: must be an integer in 0..23", "y negative");
  expect_error(c.Get("/api/pick?size=32x24&x=1.5&y=3"), "x: ", "x not whole");
  expect_error(c.Get("/api/pick?size=32x24&x=abc&y=3"), "x: ", "x not a number");
  expect_error(c.Get("/api/pick?size=32x24&x=3"), "pick: needs the pixel's x and y", "no y");
  expect_error(c.Get("/api/pick?size=32x24&x=3&y=3&mode=aip"), "mode: pick is for mip, minip, dmip and lmip", "aip");
  expect_error(c.Get("/api/pick?size=32x24&x=3&y=3&mode=vrt"), "mode: pick is for mip, minip, dmip and lmip", "vrt");
  expect_error(c.Get("/api/pick?size=32x24&x=3&y=3&c=1"), "unknown parameter 'c'", "probe's parameter");
  expect_error(c.Get("/api/probe?mode=vrt&c=1&r=1"), "mode: probe is for the projections", "probe vrt");
}

TEST(Serve, DepthColouredDisplayOfMipAndMinip) {
  const std::string input = "phantom:48x40x36";
  const Served s(input);
  auto c = s.client();
  WsClient ws(s.ws_port());
  for (const std::string mode : {"mip", "minip"}) {
    const std::string view = "azimuth=40&elevation=25&size=60x50&mode=" + mode;
    const fs::path depth = s.dir() / "d.npy", grey = s.dir() / "g.png";
    ASSERT_EQ(test::run("render " + input + " --azimuth 40 --elevation 25 --size 60x50 --mode " + mode + " -o " +
                            grey.string() + " --depth " + depth.string() + " -q",
                        s.dir())
                  .status,
              0);
    const auto npy = c.Get("/api/render?" + view + "&display=depth&format=npy");
    ASSERT_TRUE(npy);
    ASSERT_EQ(npy->status, 200) << npy->body;
    EXPECT_TRUE(npy->body == slurp_file(depth)) << "the depth .npy of mipcast render --depth";
    const auto png = c.Get("/api/render?" + view + "&display=depth&format=png");
    ASSERT_TRUE(png);
    ASSERT_EQ(png->status, 200) << png->body;
    EXPECT_EQ(png->body[25], 2) << "an RGB PNG";
    EXPECT_FALSE(png->body == slurp_file(grey));
    const std::string header = png->get_header_value("X-Depth-Range");
    ASSERT_NE(header.find(','), std::string::npos) << header;
    const std::string range[2] = {header.substr(0, header.find(',')), header.substr(header.find(',') + 1)};
    // Near and far: within the depths of the image, the first before the second.
    const std::string d = npy_data(npy->body);
    float lo = INFINITY, hi = -INFINITY;
    for (size_t i = 0; i < d.size() / 4; ++i) {
      const float v = npy_float(npy->body, i);
      if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
    }
    EXPECT_GE(std::stod(range[0]), lo - 1e-3);
    EXPECT_LT(std::stod(range[0]), std::stod(range[1]));
    EXPECT_LE(std::stod(range[1]), hi + 1e-3);
    ws.send(view + "&display=depth&format=png&id=d");
    const auto m = ws.receive();
    ASSERT_EQ(m.head.value("status", 0), 200) << m.head.dump();
    EXPECT_TRUE(m.body == png->body);
    EXPECT_EQ(m.head["headers"].value("X-Depth-Range", ""), png->get_header_value("X-Depth-Range"));
    // A moving frame by depth: colour JPEG.
    ws.send(view + "&display=depth&format=jpeg&budget=0.0001&id=j");
    EXPECT_EQ(ws.receive().head.value("type", ""), "image/jpeg");
  }
  for (const std::string bad : {"mode=aip&display=depth", "mode=vrt&display=depth", "display=sepia"})
    expect_error(c.Get("/api/render?size=16&" + bad), "display: ", bad);
}

TEST(ServeWs, VolumeRenderingMovingFramesAdaptToTheBudget) {
  const Served s("phantom:64");
  WsClient ws(s.ws_port());
  auto frame = [&](const std::string& q) { return frame_reply(ws, q, true); };
  const std::string moving = "mode=vrt&tf=ct-bone&azimuth=20&size=200x120&format=jpeg&quality=80";
  EXPECT_EQ(frame(moving + "&budget=10000"), "image/jpeg 200x120 1 90");
  EXPECT_EQ(frame(moving + "&budget=0.0001"), "image/jpeg 50x30 4 50");  // colour, a quarter of the pixels per axis
  EXPECT_EQ(frame(moving), "image/jpeg 200x120 1 80");
  EXPECT_EQ(frame("mode=vrt&tf=ct-bone&azimuth=20&size=200x120&format=png&budget=0.0001"), "image/png 200x120 1 -");
}
}  // namespace
}  // namespace mipcast
