#pragma once
// mipcast serve: the viewer's HTTP and WebSocket server (docs/viewer.md).
#include <string>

#include "options.hpp"

namespace mipcast::cli {

int cmd_serve(const InputOptions& in, const RenderOptions& r, const std::string& bind, int port, int ws_port);
/// The server's answer to one GET target ("/api/render?size=8x8"), without a socket, over a small phantom (for the
/// fuzzer): the HTTP status (0: not tried, too slow), and the reply's body.
int answer_request(const std::string& target, std::string& body);
/// The server's reply to one WebSocket request message (`text`: sent as text), the same way (empty: superseded).
std::string answer_message(const std::string& message, bool text);

}  // namespace mipcast::cli
