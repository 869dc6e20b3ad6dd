#pragma once
// Fork-join loops on std::thread, for readers: they may run in a forked reader child, where a thread pool made by
// the parent before the fork is unusable.
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <thread>
#include <vector>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// The threads a reader uses for `n` independent items: all cores, at most `n`, at least 1.
inline int reader_threads(size_t n) {
  const size_t cores = std::max(1u, std::thread::hardware_concurrency());
  return int(std::max<size_t>(1, std::min(cores, n)));
}

/// f(i, worker) for i = 0 .. n-1 on `threads` threads (worker in 0 .. threads-1; the caller's thread is worker 0).
/// When calls throw, the exception of the lowest i is rethrown once all have stopped (as a serial loop would throw
/// it); items after a failed one may be skipped.
template <class F>
void for_each_index(size_t n, int threads, const F& f) {
  std::atomic<size_t> next{0};
  std::atomic<size_t> failed_at{n};
  std::vector<std::exception_ptr> errors(size_t(std::max(threads, 1)));
  std::vector<size_t> error_index(errors.size(), n);
  const auto work = [&](int w) {
    for (size_t i = next.fetch_add(1); i < n && i < failed_at.load(); i = next.fetch_add(1)) {
      try {
        f(i, w);
      } catch (...) {
        if (i < error_index[size_t(w)]) {
          error_index[size_t(w)] = i;
          errors[size_t(w)] = std::current_exception();
        }
        size_t seen = failed_at.load();
        while (i < seen && !failed_at.compare_exchange_weak(seen, i)) {
        }
      }
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < threads; ++w) pool.emplace_back(work, w);
  work(0);
  for (auto& t : pool) t.join();
  size_t best = n;
  std::exception_ptr error;
  for (size_t w = 0; w < errors.size(); ++w)
    if (errors[w] && error_index[w] < best) best = error_index[w], error = errors[w];
  if (error) std::rethrow_exception(error);
}

MIPCAST_API_END
}  // namespace mipcast
