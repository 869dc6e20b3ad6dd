#!/usr/bin/env python3
"""Transport prototype (docs/performance.md, "The viewer and the API"): how much browser CPU a frame costs when it
arrives by fetch and when it arrives as a WebSocket message. Serves page.html, one fixed JPEG at /img, and a minimal
WebSocket endpoint at /ws that answers every message with the JPEG. A measurement tool, not part of mipcast.

    python3 bench/transport/server.py PORT FRAME.jpg
"""
import base64
import hashlib
import http.server
import os
import socket
import socketserver
import struct
import sys

FRAME = open(sys.argv[2], "rb").read()
PAGE = open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "page.html"), "rb").read()
WS_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):
        pass

    def reply(self, body, kind):
        self.send_response(200)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):
        if self.path.startswith("/img"):
            self.reply(FRAME, "image/jpeg")
        elif self.path.startswith("/ws"):
            self.websocket()
        else:
            self.reply(PAGE, "text/html")

    def websocket(self):
        accept = base64.b64encode(hashlib.sha1((self.headers["Sec-WebSocket-Key"] + WS_GUID).encode()).digest())
        self.send_response(101)
        self.send_header("Upgrade", "websocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", accept.decode())
        self.end_headers()
        self.wfile.flush()
        n = len(FRAME)  # binary frames, the length in its shortest form (RFC 6455)
        head = bytes([0x82, n]) if n < 126 else (bytes([0x82, 126]) + struct.pack(">H", n) if n < 65536 else
                                                  bytes([0x82, 127]) + struct.pack(">Q", n))
        sock, stream = self.connection, self.rfile
        while True:
            h = stream.read(2)
            if len(h) < 2 or h[0] & 15 == 8:  # closed
                return
            size = h[1] & 127
            if size == 126:
                size = struct.unpack(">H", stream.read(2))[0]
            elif size == 127:
                size = struct.unpack(">Q", stream.read(8))[0]
            stream.read(4 + size)  # the client's mask and payload
            sock.sendall(head + FRAME)


class Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
    daemon_threads = True

    def server_bind(self):
        self.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        super().server_bind()


Server(("127.0.0.1", int(sys.argv[1])), Handler).serve_forever()
