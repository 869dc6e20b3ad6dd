// The viewer's WebSocket listener (ws.hpp): Boost.Beast, one I/O thread for every connection, and one thread per
// connection that renders its requests, the newest first.
#include "ws.hpp"

#include <array>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <condition_variable>
#include <cstdio>
#include <functional>
#include <future>
#include <list>
#include <mutex>
#include <optional>
#include <thread>

#include "mipcast/error.hpp"

namespace mipcast::cli {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

namespace {

/// The host of a Host header ("host:port", "[v6]:port" or "host").
std::string host_part(const std::string& h) {
  if (!h.empty() && h.front() == '[') return h.substr(0, h.find(']') + 1);
  return h.substr(0, h.rfind(':'));
}

}  // namespace

bool loopback_address(const std::string& bind) { return bind == "127.0.0.1" || bind == "localhost" || bind == "::1"; }

bool host_allowed(const std::string& host, const std::string& bind) {
  if (host.empty() || !loopback_address(bind)) return true;
  std::string name = host_part(host);
  for (char& c : name) c = char(std::tolower(uint8_t(c)));
  return name == "localhost" || name == "127.0.0.1" || name == "[::1]";
}

struct WsServer::Impl {
  Impl(WsHandler& h, const std::string& b, int port) : handler(h), bind(b), http_port(port) {}
  WsHandler& handler;
  std::string bind;
  int http_port;
  int port = 0;
  std::atomic<int> live{0};  // connections upgraded and not yet ended
  std::mutex mu;
  bool stopped = false;
  std::list<std::weak_ptr<WsSession>> sessions;
  struct Worker {
    std::thread thread;
    std::shared_ptr<std::atomic<bool>> done;
  };
  std::list<Worker> workers;
  net::io_context ioc{1};
  // Keeps the I/O thread running until stop() (which posts to it after the last connection may have ended).
  net::executor_work_guard<net::io_context::executor_type> keep{ioc.get_executor()};
  tcp::acceptor acceptor{ioc};
  net::steady_timer retry{ioc};
  std::thread io;

  void accept();
  /// Runs `fn` on a thread of its own, joined by stop(); false once stopped.
  bool spawn(std::function<void()> fn) {
    const std::lock_guard lock(mu);
    if (stopped) return false;
    for (auto it = workers.begin(); it != workers.end();)
      if (*it->done) {
        it->thread.join();
        it = workers.erase(it);
      } else {
        ++it;
      }
    auto done = std::make_shared<std::atomic<bool>>(false);
    try {
      workers.push_back({std::thread([fn = std::move(fn), done] {
                           fn();
                           *done = true;
                         }),
                         done});
    } catch (const std::system_error&) {  // no thread to be had: the connection is refused
      return false;
    }
    return true;
  }
};

class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(tcp::socket s, WsServer::Impl& server) : ws_(std::move(s)), server_(server) {}
  ~WsSession() {
    if (counted_) --server_.live;
  }

  void run() {
    parser_.header_limit(8192);
    ws_.next_layer().expires_after(std::chrono::seconds(10));
    http::async_read(ws_.next_layer(), buf_, parser_,
                     [self = shared_from_this()](beast::error_code ec, size_t) { self->on_request(ec); });
  }

  /// Ends the connection's work: the render in progress is cancelled and the worker returns.
  void end() {
    {
      const std::lock_guard lock(mu_);
      closed_ = true;
      cancel_ = true;
    }
    cv_.notify_all();
  }

  /// Closes the socket (on the I/O thread): every operation on it completes with an error.
  void close_socket() {
    beast::error_code ec;
    ws_.next_layer().socket().close(ec);
  }

  /// The server stops (on the I/O thread): an upgraded connection is sent a close message ("going away"; after the
  /// reply being written, if any), and `done` is called once the closing handshake has ended or failed. False (and
  /// no call) when the connection was not upgraded.
  bool go_away(std::function<void()> done) {
    if (!upgraded_) return false;
    ws_.async_close(websocket::close_code::going_away, [self = shared_from_this(), done](beast::error_code) {
      self->close_socket();
      done();
    });
    return true;
  }

 private:
  void on_request(beast::error_code ec) {
    if (ec == http::error::end_of_stream || ec == beast::error::timeout || ec == net::error::operation_aborted) return;
    if (ec) return refuse(http::status::bad_request, "malformed request");
    const auto& req = parser_.get();
    const std::string host(req[http::field::host]);
    if (!host_allowed(host, server_.bind)) return refuse(http::status::forbidden, "unknown host");
    if (req.method() != http::verb::get || req.target() != "/ws") return refuse(http::status::not_found, "not found");
    if (!websocket::is_upgrade(req))
      return refuse(http::status::upgrade_required, "a WebSocket upgrade of /ws is expected");
    const std::string origin(req[http::field::origin]);
    const std::string page = "http://" + host_part(host);
    if (!origin.empty() && origin != page + ":" + std::to_string(server_.http_port) &&
        !(server_.http_port == 80 && origin == page))
      return refuse(http::status::forbidden, "only the viewer's own page may connect");
    if (server_.live.fetch_add(1) >= kWsClients) {
      --server_.live;
      return refuse(http::status::service_unavailable,
                    "at most " + std::to_string(kWsClients) + " WebSocket connections at once");
    }
    counted_ = true;
    ws_.next_layer().expires_never();
    auto timeouts = websocket::stream_base::timeout::suggested(beast::role_type::server);
    timeouts.handshake_timeout = std::chrono::seconds(10);
    timeouts.idle_timeout = std::chrono::seconds(60);  // a silent peer is pinged, then dropped
    ws_.set_option(timeouts);
    ws_.read_message_max(kWsMessageMax);
    ws_.binary(true);
    ws_.async_accept(req, [self = shared_from_this()](beast::error_code ec) { self->on_accept(ec); });
  }

  void refuse(http::status status, const std::string& why) {
    auto res = std::make_shared<http::response<http::string_body>>(status, 11);
    res->set(http::field::content_type, "text/plain");
    res->keep_alive(false);
    res->body() = why + "\n";
    res->prepare_payload();
    ws_.next_layer().expires_after(std::chrono::seconds(10));
    http::async_write(ws_.next_layer(), *res, [self = shared_from_this(), res](beast::error_code, size_t) {
      beast::error_code ignored;
      self->ws_.next_layer().socket().shutdown(tcp::socket::shutdown_send, ignored);
    });
  }

  void on_accept(beast::error_code ec) {
    if (ec) return;
    upgraded_ = true;
    if (!server_.spawn([self = shared_from_this()] { self->work(); })) return;
    read();
  }

  void read() {
    ws_.async_read(rbuf_, [self = shared_from_this()](beast::error_code ec, size_t) { self->on_read(ec); });
  }

  void on_read(beast::error_code ec) {
    if (ec) return end();  // closed by the client, a protocol error, a timeout or the server's stop
    {
      const std::lock_guard lock(mu_);
      pending_ = Request{beast::buffers_to_string(rbuf_.data()), ws_.got_text(), false, Clock::now()};
      pending_->moving = pending_->text && server_.handler.moving(pending_->message);
      if (rendering_ && !(running_moving_ && pending_->moving)) cancel_ = true;  // the newest request wins
    }
    rbuf_.consume(rbuf_.size());
    cv_.notify_all();
    read();
  }

  /// The connection's renders, one at a time, the newest request first; a reply waits for the last one's write
  /// (the next render overlaps it). So a client that reads slowly gets fewer frames, never a queue of them.
  void work() {
    for (;;) {
      Request r;
      Clock::time_point started;
      {
        std::unique_lock lock(mu_);
        cv_.wait(lock, [&] { return closed_ || pending_; });
        if (closed_) return;
        r = std::move(*pending_);
        pending_.reset();
        cancel_ = false;
        rendering_ = true;
        running_moving_ = r.moving;
        started = Clock::now();
      }
      WsReply reply = server_.handler.answer(r.message, r.text, cancel_, pace_);
      const Clock::time_point ready = Clock::now();
      {
        std::unique_lock lock(mu_);
        rendering_ = false;
        if (reply.head.empty()) continue;
        cv_.wait(lock, [&] { return closed_ || !writing_; });
        if (closed_) return;
        writing_ = true;
      }
      const Timing t{ms(started - r.received), ms(ready - started), ready};
      net::post(ws_.get_executor(), [self = shared_from_this(), reply = std::move(reply), t]() mutable {
        self->write(std::move(reply), t);
      });
    }
  }

  using Clock = std::chrono::steady_clock;
  static double ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }
  /// A reply's times on the server: from the request's arrival to its render's start, from there to the reply
  /// being ready, and when it was.
  struct Timing {
    double wait, answer;
    Clock::time_point ready;
  };

  /// Writes a reply, its head with the server's times (ms): `wait` (the request's arrival to its render's start),
  /// `answer` (render and encode) and `hold` (the reply ready to its write's start).
  void write(WsReply reply, const Timing& t) {
    char timing[160];
    std::snprintf(timing, sizeof timing, ", \"timing\": {\"wait\": %.3f, \"answer\": %.3f, \"hold\": %.3f}}\n", t.wait,
                  t.answer, ms(Clock::now() - t.ready));
    out_ = std::move(reply);
    out_.head.pop_back();  // its closing brace
    out_.head += timing;
    ws_.next_layer().expires_after(std::chrono::seconds(kWsWriteSeconds));  // a client that does not read is dropped
    const std::array<net::const_buffer, 2> buffers{net::buffer(out_.head), net::buffer(out_.body)};
    ws_.async_write(buffers, [self = shared_from_this()](beast::error_code ec, size_t) {
      self->ws_.next_layer().expires_never();
      {
        const std::lock_guard lock(self->mu_);
        self->writing_ = false;
      }
      self->cv_.notify_all();
      if (ec) self->end();
    });
  }

  struct Request {
    std::string message;
    bool text = true, moving = false;
    Clock::time_point received;
  };

  websocket::stream<beast::tcp_stream> ws_;
  WsServer::Impl& server_;
  beast::flat_buffer buf_, rbuf_;
  http::request_parser<http::empty_body> parser_;
  WsReply out_;
  FramePace pace_;
  bool counted_ = false, upgraded_ = false;
  std::mutex mu_;
  std::condition_variable cv_;
  std::optional<Request> pending_;
  bool closed_ = false, rendering_ = false, running_moving_ = false, writing_ = false;
  std::atomic<bool> cancel_{false};
};

void WsServer::Impl::accept() {
  acceptor.async_accept(ioc, [this](beast::error_code ec, tcp::socket s) {
    if (!acceptor.is_open()) return;
    if (ec) {  // e.g. out of file descriptors: try again a little later
      retry.expires_after(std::chrono::milliseconds(100));
      retry.async_wait([this](beast::error_code e) {
        if (!e && acceptor.is_open()) accept();
      });
      return;
    }
    {
      beast::error_code ignored;
      s.set_option(tcp::no_delay(true), ignored);
      auto session = std::make_shared<WsSession>(std::move(s), *this);
      bool room = false;
      {
        const std::lock_guard lock(mu);
        sessions.remove_if([](const std::weak_ptr<WsSession>& w) { return w.expired(); });
        room = !stopped && sessions.size() < size_t(kWsConnections);
        if (room) sessions.push_back(session);
      }
      if (room) session->run();  // else the socket closes with the session
    }
    accept();
  });
}

WsServer::WsServer(WsHandler& handler, const std::string& bind, int port, int http_port)
    : impl_(std::make_unique<Impl>(handler, bind, http_port)) {
  beast::error_code ec;
  tcp::resolver resolver(impl_->ioc);
  const auto found = resolver.resolve(bind, std::to_string(port), tcp::resolver::numeric_service, ec);
  if (!ec && !found.empty()) {
    const tcp::endpoint at = found.begin()->endpoint();
    impl_->acceptor.open(at.protocol(), ec);
    // As the HTTP listener: a restart may take the port of connections still in TIME_WAIT (a stop closes them).
    if (!ec) impl_->acceptor.set_option(tcp::acceptor::reuse_address(true), ec);
    if (!ec) impl_->acceptor.bind(at, ec);
    if (!ec) impl_->acceptor.listen(net::socket_base::max_listen_connections, ec);
    if (!ec) impl_->port = impl_->acceptor.local_endpoint(ec).port();
  }
  if (ec || found.empty())
    throw Error("--ws-port: cannot listen on " + bind + ":" + std::to_string(port) + ": " + ec.message());
}

WsServer::~WsServer() { stop(); }

int WsServer::port() const { return impl_->port; }

void WsServer::start() {
  impl_->accept();
  impl_->io = std::thread([this] { impl_->ioc.run(); });
}

void WsServer::stop() {
  Impl& s = *impl_;
  std::list<std::shared_ptr<WsSession>> open;
  std::list<Impl::Worker> workers;
  {
    const std::lock_guard lock(s.mu);
    if (s.stopped) return;
    s.stopped = true;
    for (const auto& w : s.sessions)
      if (auto p = w.lock()) open.push_back(p);
    workers.swap(s.workers);
  }
  auto close_all = [&s, &open] {
    for (const auto& p : open) p->close_socket();
  };
  if (s.io.joinable()) {  // on the I/O thread, which owns the sockets
    // Each upgraded connection is sent a close message, and has a second for the closing handshake.
    struct Closing {
      std::mutex mu;
      std::condition_variable cv;
      int left = 0;
    };
    auto closing = std::make_shared<Closing>();
    auto on_io = [&s](const std::function<void()>& fn) {
      std::promise<void> done;
      net::post(s.ioc, [&] {
        fn();
        done.set_value();
      });
      done.get_future().wait();
    };
    on_io([&] {
      beast::error_code ignored;
      s.acceptor.close(ignored);
      s.retry.cancel();
      for (const auto& p : open) {
        const bool sent = p->go_away([closing] {
          const std::lock_guard lock(closing->mu);
          --closing->left;
          closing->cv.notify_all();
        });
        if (sent) {
          const std::lock_guard lock(closing->mu);
          ++closing->left;
        }
      }
    });
    {
      std::unique_lock lock(closing->mu);
      closing->cv.wait_for(lock, std::chrono::seconds(1), [&] { return closing->left == 0; });
    }
    on_io(close_all);
  } else {
    beast::error_code ignored;
    s.acceptor.close(ignored);
    close_all();
  }
  for (const auto& p : open) p->end();
  for (auto& w : workers) w.thread.join();
  s.keep.reset();
  if (s.io.joinable()) {
    s.ioc.stop();
    s.io.join();
  }
}

}  // namespace mipcast::cli
