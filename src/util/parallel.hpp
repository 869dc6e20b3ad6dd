#pragma once
// The one place mipcast hands work to threads: fork-join loops on oneTBB.
//
// ThreadSanitizer builds use std::thread instead, with the same fork-join semantics: TBB's scheduler is a
// library TSan does not instrument, so it cannot see the ordering TBB gives between starting a task, the
// task, and the loop's return, and it reports races that are not there. With std::thread (creation and join
// are intercepted) TSan checks everything mipcast's own code shares between workers.
#include <algorithm>
#include <atomic>
#include <cstddef>

#if defined(__SANITIZE_THREAD__)
#define MIPCAST_STD_THREADS 1
#include <thread>
#include <vector>
#else
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <map>
#include <memory>
#include <mutex>
#endif

namespace mipcast {

#if defined(MIPCAST_STD_THREADS)

/// f(w) for w = 0 .. n-1, all at once, each on its own thread.
template <class F>
void run_workers(int n, const F& f) {
  std::vector<std::thread> pool;
  for (int w = 1; w < n; ++w) pool.emplace_back([&f, w] { f(w); });
  f(0);
  for (auto& t : pool) t.join();
}

/// f(lo, hi) over chunks of [begin, end) of about `grain` indices, on at most `threads` threads.
template <class F>
void parallel_chunks(size_t begin, size_t end, size_t grain, int threads, const F& f) {
  std::atomic<size_t> next{begin};
  grain = std::max<size_t>(grain, 1);
  run_workers(threads, [&](int) {
    for (size_t lo = next.fetch_add(grain); lo < end; lo = next.fetch_add(grain)) f(lo, std::min(end, lo + grain));
  });
}

/// f(i) for every i in [begin, end), on all cores; returns when all are done.
template <class Index, class F>
void parallel_for_each(Index begin, Index end, const F& f) {
  const int threads = int(std::max(1u, std::thread::hardware_concurrency()));
  std::atomic<Index> next{begin};
  run_workers(threads, [&](int) {
    for (Index i = next.fetch_add(1); i < end; i = next.fetch_add(1)) f(i);
  });
}

#else

/// One arena per thread count, kept for the whole run: a new arena per call makes its workers join late
/// (about 0.2 ms here, a few percent of a fast frame). Calls from several threads at once share an arena's n
/// slots, so together they use at most n threads; none of mipcast's loops waits for another thread.
inline tbb::task_arena& arena_of(int n) {
  static std::mutex m;
  static auto* arenas = new std::map<int, std::unique_ptr<tbb::task_arena>>;  // never destroyed: used until exit
  std::lock_guard<std::mutex> lock(m);
  std::unique_ptr<tbb::task_arena>& a = (*arenas)[n];
  if (!a) a = std::make_unique<tbb::task_arena>(n);
  return *a;
}

template <class F>
void run_workers(int n, const F& f) {
  if (n <= 1) {  // on the calling thread: concurrent single-worker calls never wait for an arena slot
    f(0);
    return;
  }
  arena_of(n).execute([&] {
    tbb::parallel_for(
        0, n, [&](int w) { f(w); }, tbb::simple_partitioner());
  });
}

template <class F>
void parallel_chunks(size_t begin, size_t end, size_t grain, int threads, const F& f) {
  if (threads <= 1) {
    grain = std::max<size_t>(grain, 1);
    for (size_t lo = begin; lo < end; lo += grain) f(lo, std::min(end, lo + grain));
    return;
  }
  arena_of(threads).execute([&] {
    tbb::parallel_for(tbb::blocked_range<size_t>(begin, end, grain),
                      [&](const tbb::blocked_range<size_t>& r) { f(r.begin(), r.end()); });
  });
}

template <class Index, class F>
void parallel_for_each(Index begin, Index end, const F& f) {
  tbb::parallel_for(begin, end, [&](Index i) { f(i); });
}

#endif

}  // namespace mipcast
