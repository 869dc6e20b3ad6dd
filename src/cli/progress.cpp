#include "progress.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <streambuf>

namespace mipcast::cli {

namespace {

std::atomic<bool> quiet_flag{false};

class NullBuffer : public std::streambuf {
 protected:
  int overflow(int c) override { return c; }
  std::streamsize xsputn(const char*, std::streamsize n) override { return n; }
};

std::string format_seconds(double s) {
  std::ostringstream o;
  o.setf(std::ios::fixed);
  if (s < 60) {
    o.precision(1);
    o << s << " s";
  } else {
    o << int(s) / 60 << " min " << int(s) % 60 << " s";
  }
  return o.str();
}

constexpr int kBarWidth = 30;

}  // namespace

void set_quiet(bool q) { quiet_flag = q; }
bool quiet() { return quiet_flag; }
bool show_progress() { return !quiet_flag && isatty(STDERR_FILENO); }

std::ostream& chatter() {
  static NullBuffer null_buffer;
  static std::ostream null_stream(&null_buffer);
  return quiet_flag ? null_stream : std::cerr;
}

ProgressBar::ProgressBar(std::string label, bool enabled)
    : label_(std::move(label)), enabled_(enabled), start_(std::chrono::steady_clock::now()) {}

ProgressBar::~ProgressBar() { done(); }

void ProgressBar::update(double fraction, const std::string& detail) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  if (drawn_ && fraction < 1 && now - last_ < std::chrono::milliseconds(100)) return;
  last_ = now;
  draw(std::clamp(fraction, 0.0, 1.0), detail);
}

void ProgressBar::draw(double f, const std::string& detail) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const int filled = int(std::lround(f * kBarWidth));
  std::string line =
      "\r" + label_ + " [" + std::string(size_t(filled), '#') + std::string(size_t(kBarWidth - filled), '-') + "] ";
  char pct[16];
  std::snprintf(pct, sizeof pct, "%3d%%", int(f * 100));
  line += pct;
  if (!detail.empty()) line += "  " + detail;
  if (f > 0.02 && f < 1) line += "  ETA " + format_seconds(elapsed * (1 - f) / f);
  line += "\033[K";  // erase the rest of a longer previous line
  std::cerr << line << std::flush;
  drawn_ = true;
}

void ProgressBar::done() {
  if (drawn_) std::cerr << "\r\033[K" << std::flush;
  drawn_ = false;
}

Spinner::Spinner(std::string label, bool enabled) : label_(std::move(label)) {
  if (!enabled) return;
  // Draws with write(2) and snprintf only: the readers fork a child while this thread runs, and a stdio lock
  // held here at that moment would stay locked in the child.
  thread_ = std::thread([this] {
    const auto start = std::chrono::steady_clock::now();
    bool drawn = false;
    char line[512];
    while (!stop_) {
      // Draw only after a moment: quick steps leave no trace.
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (s >= 0.3) {
        const int n = std::snprintf(line, sizeof line, "\r%s  %.1f s\033[K", label_.c_str(), s);
        if (n > 0 && ::write(STDERR_FILENO, line, std::min(size_t(n), sizeof line - 1)) < 0) return;
        drawn = true;
      }
      for (int i = 0; i < 10 && !stop_; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    if (drawn && ::write(STDERR_FILENO, "\r\033[K", 4) < 0) return;
  });
}

Spinner::~Spinner() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

}  // namespace mipcast::cli
