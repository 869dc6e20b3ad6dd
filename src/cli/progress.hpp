#pragma once
// What the command says on stderr besides errors: progress bars (only on a terminal) and chatter lines
// (loaded ..., bricked ...), both silenced by --quiet. Results on stdout and errors are never silenced.
#include <atomic>
#include <chrono>
#include <ostream>
#include <string>
#include <thread>

namespace mipcast::cli {

/// --quiet: no chatter, no progress.
void set_quiet(bool quiet);
bool quiet();
/// Progress is drawn when stderr is a terminal and --quiet is off (never in pipes, files or CI logs).
bool show_progress();
/// The stream for chatter lines: std::cerr, or a stream that drops everything under --quiet.
std::ostream& chatter();

/// One line on stderr, redrawn in place: `label [#######-------]  45%  ETA 3.2 s`, at most 10 times a second.
/// Does nothing unless show_progress(). update() and done() may be called from any one thread at a time.
class ProgressBar {
 public:
  explicit ProgressBar(std::string label, bool enabled = show_progress());
  ~ProgressBar();
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  /// fraction in 0..1; `detail` (e.g. "12/36") is shown after the percentage.
  void update(double fraction, const std::string& detail = "");
  /// Erases the line (also done by the destructor).
  void done();

 private:
  void draw(double fraction, const std::string& detail);
  std::string label_;
  bool enabled_;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_, last_;
};

/// For a step with no fraction to report (loading): `label  1.4 s` redrawn by a thread until destroyed.
class Spinner {
 public:
  explicit Spinner(std::string label, bool enabled = show_progress());
  ~Spinner();
  Spinner(const Spinner&) = delete;
  Spinner& operator=(const Spinner&) = delete;

 private:
  std::string label_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace mipcast::cli
