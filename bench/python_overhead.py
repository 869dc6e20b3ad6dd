#!/usr/bin/python3
"""The cost of rendering from Python against the same renders through the C++ API, in one run.

The C++ side is bench/renderer_api.cpp (Google Benchmark: Renderer::view + Renderer::render of the
512x512x376 phantom at 512x512, zoom 1, a turn about z in 36 frames, one repetition per turn, after one
untimed turn); the Python side renders the same 36 views with Renderer.render, also after one untimed turn.
Rounds alternate between the two so that both see the same phases of the machine. Prints ms per frame (the
mean over a turn): median and min..max over the turns, the ratios of the medians, of the minima and the
median of each round's ratio (which pairs the two sides of a round, so that slow changes of the machine's load
cancel); then the time each
Python call spends outside the library's render (argument parsing, the view, the output array, the int16
conversion): its wall time minus RenderStats.seconds.

    /usr/bin/python3 bench/python_overhead.py [--turns 2] [--rounds 10] [--threads N]   (after the release build)
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "build", "release", "python"))
import mipcast  # noqa: E402

FRAMES = 36


def cpp_turns(bench, turns, threads):
    out = subprocess.run([bench, f"--threads={threads}", f"--benchmark_repetitions={turns}", "--benchmark_format=json"],
                         check=True, capture_output=True, text=True).stdout
    runs = [b for b in json.loads(out)["benchmarks"] if b.get("run_type") == "iteration"]
    assert all(b["time_unit"] == "ms" for b in runs)
    return [b["real_time"] for b in runs], runs[0].get("label", "")


def python_turns(r, turns, own, lib):
    """ms per frame for each turn; appends each call's time outside the library's render to `own` (µs) and
    each turn's library time per frame (RenderStats.seconds) to `lib` (ms)."""
    times = []
    for _ in range(turns):
        t0 = time.perf_counter()
        in_lib = 0.0
        for i in range(FRAMES):
            c0 = time.perf_counter()
            _, stats = r.render(azimuth=360 * i / FRAMES, size=(512, 512), zoom=1.0, return_stats=True)
            own.append((time.perf_counter() - c0 - stats["seconds"]) * 1e6)
            in_lib += stats["seconds"]
        times.append((time.perf_counter() - t0) / FRAMES * 1e3)
        lib.append(in_lib / FRAMES * 1e3)
    return times


def summary(name, t):
    return f"{name}: median {statistics.median(t):.2f} ms/frame, min..max {min(t):.2f}..{max(t):.2f} over {len(t)} turns"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", default=os.path.join(ROOT, "build", "release", "mipcast_renderer_bench"))
    ap.add_argument("--turns", type=int, default=2, help="turns of 36 frames per side and round")
    ap.add_argument("--rounds", type=int, default=10, help="rounds, each C++ then Python")
    ap.add_argument("--threads", type=int, default=0, help="render threads on both sides (0: all cores)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    r = mipcast.Renderer(mipcast.phantom((512, 512, 376), spacing=(0.7, 0.7, 1.0)), threads=args.threads)
    print(f"Python: phantom and bricking {time.perf_counter() - t0:.2f} s; {r.threads} threads, SIMD {r.simd_target}")
    python_turns(r, 1, [], [])  # warm-up
    cpp, py, own, lib, paired = [], [], [], [], []
    label = ""
    for _ in range(args.rounds):
        t, label = cpp_turns(args.bench, args.turns, args.threads)
        p = python_turns(r, args.turns, own, lib)
        cpp += t
        py += p
        paired.append(statistics.median(p) / statistics.median(t))
    print(f"C++: {label}")
    print(summary("C++ Renderer::view + render", cpp))
    print(summary("Python Renderer.render", py))
    print(summary("  of which in the library (RenderStats.seconds)", lib))
    print(f"ratio (Python / C++) of the medians: {statistics.median(py) / statistics.median(cpp):.3f}, of the minima: "
          f"{min(py) / min(cpp):.3f}, median of the rounds' ratios: {statistics.median(paired):.3f}")
    print(f"Python's own time per call (render() minus the library's RenderStats.seconds): median "
          f"{statistics.median(own):.0f} µs, min..max {min(own):.0f}..{max(own):.0f} µs over {len(own)} calls "
          f"({statistics.median(own) / 1e3 / statistics.median(py) * 100:.2f}% of the median frame)")


if __name__ == "__main__":
    main()
