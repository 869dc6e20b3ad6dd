#!/usr/bin/env python3
"""Requests per second of `GET /api/render` from one client in sequence (docs/performance.md).

    mipcast serve phantom:512x512x376 --port 8123 &
    python3 bench/api_rate.py --port 8123 --elevations 0,30,60 --formats png,jpeg

One keep-alive connection; per elevation and format a warm-up of 12 requests, then 72 requests at azimuths
0..355 in 5 degree steps. Prints requests per second and the medians (min..max) of the request time and of the
server's X-Render-Ms and X-Encode-Ms.
"""
import argparse
import http.client
import statistics
import sys
import time


def spread(xs):
    return f"{statistics.median(xs):.1f} ({min(xs):.1f}..{max(xs):.1f})"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--elevations", default="0,30,60")
    ap.add_argument("--formats", default="png")
    a = ap.parse_args()
    conn = http.client.HTTPConnection(a.host, a.port, timeout=60)

    def get(query):
        t = time.perf_counter()
        conn.request("GET", "/api/render?" + query)
        r = conn.getresponse()
        r.read()
        if r.status != 200:
            sys.exit(f"api_rate: {query}: HTTP {r.status}")
        return (time.perf_counter() - t) * 1e3, float(r.getheader("X-Render-Ms") or 0), float(
            r.getheader("X-Encode-Ms") or 0)

    print("| elevation | format | requests/s | request ms | render ms | encode ms |")
    print("|---|---|---|---|---|---|")
    for el in a.elevations.split(","):
        for fmt in a.formats.split(","):
            q = lambda az: f"azimuth={az}&elevation={el}&size={a.size}&format={fmt}"
            for az in range(0, 60, 5):
                get(q(az))
            t0 = time.perf_counter()
            rows = [get(q(az)) for az in range(0, 360, 5)]
            rate = len(rows) / (time.perf_counter() - t0)
            total, render, encode = (list(c) for c in zip(*rows))
            print(f"| {el} | {fmt} | {rate:.1f} | {spread(total)} | {spread(render)} | {spread(encode)} |")


if __name__ == "__main__":
    main()
