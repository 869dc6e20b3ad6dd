// The SIGBUS handler behind MappingWatch (mapping_watch.hpp) and the registry of watched mappings it reads.
#include "mipcast/mapping_watch.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <mutex>

#include "mipcast/error.hpp"

namespace mipcast {

namespace {

// One watched mapping, as the handler sees it: [begin, end) in whole pages (0 when free), and its flag. The handler
// only reads begin and end and sets the flag; slots are taken and freed under `registry_mutex`.
struct Slot {
  std::atomic<uintptr_t> begin{0}, end{0};
  std::atomic<bool> faulted{false};
  const MappingWatch* owner = nullptr;  // under registry_mutex
};

constexpr int kSlots = 1024;
Slot slots[kSlots];
std::mutex registry_mutex;
struct sigaction previous_action {};

// A SIGBUS in a watched mapping: zero pages over the whole mapping (one anonymous mapping in its place; the reads go
// on and take zeros), the mapping marked, and the faulting read done again on return. Any other SIGBUS goes to the
// handler that was there before, or takes the default action (the process ends as it would have).
void on_sigbus(int sig, siginfo_t* info, void* context) {
  const int saved_errno = errno;
  const uintptr_t at = uintptr_t(info->si_addr);
  if (info->si_code > 0)  // raised by a fault, not sent
    for (Slot& s : slots) {
      const uintptr_t b = s.begin.load(std::memory_order_acquire), e = s.end.load(std::memory_order_acquire);
      if (b == 0 || at < b || at >= e) continue;
      s.faulted.store(true, std::memory_order_release);
      // mmap is a plain system call (no lock of the C library), so it is safe here.
      if (mmap(reinterpret_cast<void*>(b), e - b, PROT_READ, MAP_PRIVATE | MAP_ANONYMOUS | MAP_FIXED, -1, 0) !=
          MAP_FAILED) {
        errno = saved_errno;
        return;
      }
      break;
    }
  errno = saved_errno;
  if (previous_action.sa_flags & SA_SIGINFO) {
    if (previous_action.sa_sigaction) return previous_action.sa_sigaction(sig, info, context);
  } else if (previous_action.sa_handler != SIG_DFL && previous_action.sa_handler != SIG_IGN) {
    return previous_action.sa_handler(sig);
  }
  // The default action: a fault happens again on return and ends the process; a sent signal is sent again.
  struct sigaction dfl {};
  dfl.sa_handler = SIG_DFL;
  sigemptyset(&dfl.sa_mask);
  sigaction(SIGBUS, &dfl, nullptr);
  if (info->si_code <= 0) raise(SIGBUS);
}

void install_handler() {
  static std::once_flag once;
  std::call_once(once, [] {
    struct sigaction sa {};
    sa.sa_sigaction = on_sigbus;
    sa.sa_flags = SA_SIGINFO | SA_ONSTACK | SA_RESTART;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGBUS, &sa, &previous_action);
  });
}

}  // namespace

MappingWatch::MappingWatch(const void* addr, size_t bytes, int fd, const struct stat& as_mapped, std::string name)
    : as_mapped_(as_mapped), name_(std::move(name)) {
  install_handler();
  fd_ = fcntl(fd, F_DUPFD_CLOEXEC, 0);
  if (fd_ < 0) throw Error(name_ + ": " + std::strerror(errno));
  const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  const uintptr_t b = uintptr_t(addr), e = (b + bytes + page - 1) / page * page;
  std::lock_guard<std::mutex> lock(registry_mutex);
  for (int i = 0; i < kSlots; ++i) {
    Slot& s = slots[i];
    if (s.begin.load(std::memory_order_relaxed) != 0) continue;
    s.faulted.store(false, std::memory_order_relaxed);
    s.owner = this;
    s.end.store(e, std::memory_order_release);
    s.begin.store(b, std::memory_order_release);
    slot_ = i;
    return;
  }
  ::close(fd_);
  throw Error(name_ + ": cannot watch more than " + std::to_string(kSlots) + " mapped files at once");
}

MappingWatch::~MappingWatch() {
  {
    std::lock_guard<std::mutex> lock(registry_mutex);
    Slot& s = slots[slot_];
    s.begin.store(0, std::memory_order_release);
    s.end.store(0, std::memory_order_release);
    s.owner = nullptr;
  }
  ::close(fd_);
}

const std::atomic<bool>& MappingWatch::faulted_flag() const { return slots[slot_].faulted; }

bool MappingWatch::changed() const {
  if (faulted()) return true;
  struct stat now {};
  if (fstat(fd_, &now) != 0) return true;
  return now.st_size != as_mapped_.st_size || now.st_mtim.tv_sec != as_mapped_.st_mtim.tv_sec ||
         now.st_mtim.tv_nsec != as_mapped_.st_mtim.tv_nsec;
}

void MappingWatch::check() const {
  if (changed()) throw Error(name_ + ": changed while in use (the mapped file was truncated or rewritten)");
}

void check_mappings(const void* p, size_t bytes) {
  const uintptr_t a = uintptr_t(p), z = a + bytes;
  std::lock_guard<std::mutex> lock(registry_mutex);
  for (const Slot& s : slots) {
    const uintptr_t b = s.begin.load(std::memory_order_relaxed), e = s.end.load(std::memory_order_relaxed);
    if (b != 0 && a < e && z > b) s.owner->check();
  }
}

}  // namespace mipcast
