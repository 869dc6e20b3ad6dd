// The viewer's WebSocket (docs/viewer.md): render requests as text messages, frames as binary messages, on a
// listener beside the HTTP server's (cpp-httplib has no WebSocket support), over Boost.Beast.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

namespace mipcast::cli {

class WsSession;

/// What a connection's recent frames cost, by which the server chooses the resolution and JPEG quality of its
/// next moving frame (docs/viewer.md, "Moving and at rest"). Each connection has one.
struct FramePace {
  /// The render and encode time (ms) of the connection's last frames at 1/1, 1/2 and 1/4 of the pixels per axis
  /// (an average of the last ones; 0: none), and the frame count when each was last measured.
  std::array<double, 3> ms{};
  std::array<int64_t, 3> at{};
  int64_t frames = 0;
};

/// A reply: a line of JSON (an object) and the image.
struct WsReply {
  std::string head, body;
};

/// What a WebSocket connection asks of the server.
class WsHandler {
 public:
  virtual ~WsHandler() = default;
  /// The reply to one request message (`text`: a text message; the query of /api/render). Blocks while it renders;
  /// returns an empty head when `cancel` was set meanwhile (a newer request of the connection wins). `pace` is the
  /// connection's, read and updated by its moving frames.
  virtual WsReply answer(const std::string& message, bool text, const std::atomic<bool>& cancel, FramePace& pace) = 0;
  /// Whether a text request message asks for a moving frame, whose render the next moving frame's request does
  /// not supersede.
  virtual bool moving(const std::string& message) const = 0;
};

/// At most this many WebSocket connections at once; a further upgrade is answered 503.
constexpr int kWsClients = 8;
/// At most this many connections in all (upgraded or in their upgrade handshake, 20 s at most); further ones are
/// closed at once.
constexpr int kWsConnections = 24;
/// How long a reply's write may take before the connection is dropped.
constexpr int kWsWriteSeconds = 30;

/// Whether `bind` names this machine only (127.0.0.1, localhost, ::1).
bool loopback_address(const std::string& bind);
/// Whether a request with this Host header may be answered by a server bound to `bind`: on loopback only the names
/// of this machine (a page of another site that rebinds its name to 127.0.0.1 is refused), elsewhere any.
bool host_allowed(const std::string& host, const std::string& bind);
/// The largest request message accepted (a larger one closes the connection with code 1009).
constexpr size_t kWsMessageMax = 1 << 16;

/// Listens on `bind`:`port` (0: any free port) for upgrades of GET /ws with an allowed Host whose Origin, if any, is
/// the HTTP server's page (`http_port` on the host the client named). Each connection renders one request at a time and
/// has at most one request pending and one reply being written. A newer request replaces the pending one, which gets no
/// reply, and cancels the one rendering (no reply either) unless both ask for moving frames (format=jpeg): a moving
/// view needs frames, so its render finishes and the newest view is rendered next.
class WsServer {
 public:
  WsServer(WsHandler& handler, const std::string& bind, int port, int http_port);
  ~WsServer();
  WsServer(const WsServer&) = delete;
  WsServer& operator=(const WsServer&) = delete;
  int port() const;
  /// Starts serving on a thread of its own.
  void start();
  /// Closes the listener and every connection (renders in progress are cancelled; each open connection gets a close
  /// message, code 1001 "going away", and up to a second for the client's), and waits for their threads.
  void stop();

 private:
  friend class WsSession;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mipcast::cli
