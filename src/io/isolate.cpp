#include "isolate.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <functional>
#include <new>
#include <type_traits>
#include <vector>

#include "itk_module.hpp"
#include "mipcast/error.hpp"
#include "readers.hpp"

namespace mipcast {

namespace {

// A flat encoding of Loaded: fixed-size fields as bytes, strings and vectors with a length first.
struct Out {
  std::string s;
  template <class T>
  void pod(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    s.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  void str(const std::string& v) {
    pod(uint64_t(v.size()));
    s += v;
  }
};

struct In {
  const std::string& s;
  size_t at = 0;
  void need(size_t n) {
    if (n > s.size() - at) throw Error("reader child: short message");
  }
  template <class T>
  void pod(T& v) {
    need(sizeof v);
    std::memcpy(&v, s.data() + at, sizeof v);
    at += sizeof v;
  }
  void str(std::string& v) {
    uint64_t n = 0;
    pod(n);
    need(n);
    v = s.substr(at, n);
    at += n;
  }
};

// The fields of Loaded in one order, for both directions (A is Out or In).
template <class A, class L>
void fields(A& a, L& l) {
  auto& v = l.volume;
  auto& i = l.info;
  a.pod(v.dims);
  a.pod(v.spacing);
  a.pod(v.type);
  a.pod(v.map);
  a.pod(v.min_raw);
  a.pod(v.max_raw);
  a.str(i.format);
  a.str(i.stored_type);
  a.pod(i.dims_as_read);
  a.pod(i.spacing_as_read);
  a.pod(i.direction);
  a.pod(i.axis_to_canonical);
  a.pod(i.flipped);
  a.pod(i.obliquity_deg);
  a.pod(i.has_orientation);
  a.str(i.series_uid);
  a.pod(i.series_count);
  a.pod(i.slice_count);
  a.pod(l.place);
}

// The message: a status byte ('V' volume, 'P' plan, 'E' error text, 'M' memory error text), a 64-bit length and that
// many bytes (the encoded fields, or the text). The voxels of a 'V' message are in the shared memory file the parent
// made before the fork (written there before the message is sent), or, without one, follow the message in the pipe.
std::string message(char status, const std::string& body) {
  Out o;
  o.s.push_back(status);
  o.pod(uint64_t(body.size()));
  o.s += body;
  return o.s;
}

std::string encode(const VoxelPlan& p) {
  Out o;
  o.str(p.file);
  o.pod(p.offset);
  o.str(p.type);
  o.pod(p.first);
  o.pod(p.dims);
  o.pod(p.spacing);
  o.str(p.compression);
  o.pod(p.stream_start);
  return o.s;
}

void decode(In& in, VoxelPlan& p) {
  in.str(p.file);
  in.pod(p.offset);
  in.str(p.type);
  in.pod(p.first);
  in.pod(p.dims);
  in.pod(p.spacing);
  in.str(p.compression);
  in.pod(p.stream_start);
  if (p.file.empty()) throw Error("reader child: inconsistent message");
}

std::string encode(const Loaded& l) {
  Out o;
  fields(o, l);
  o.pod(uint64_t(l.info.warnings.size()));
  for (const auto& w : l.info.warnings) o.str(w);
  o.pod(uint64_t(l.volume.raw.size()));
  return o.s;
}

Loaded decode(In& in) {
  Loaded l;
  fields(in, l);
  uint64_t nw = 0, n = 0;
  in.pod(nw);
  if (nw > 1000) throw Error("reader child: inconsistent message");
  l.info.warnings.resize(nw);
  for (auto& w : l.info.warnings) in.str(w);
  in.pod(n);
  if (n != l.volume.voxel_count()) throw Error("reader child: inconsistent volume");
  return l;
}

bool write_all(int fd, const char* p, size_t size) {
  size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd, p + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += size_t(n);
  }
  return true;
}

// All `size` bytes from fd; false on EOF, error, or when nothing arrives for `idle_ms`.
// Reads all of p[0 .. size-1]; false (timed_out set) when nothing comes for idle_ms. `tick`, when given, is called
// about every 100 ms while waiting.
bool read_all(int fd, char* p, size_t size, int idle_ms, bool& timed_out, const std::function<void()>& tick = {}) {
  size_t done = 0;
  int waited = 0;
  while (done < size) {
    pollfd pfd{fd, POLLIN, 0};
    const int slice = tick ? std::min(100, idle_ms - waited) : idle_ms;
    const int r = ::poll(&pfd, 1, std::max(slice, 0));
    if (r < 0 && errno == EINTR) continue;
    if (r == 0 && tick && waited + slice < idle_ms) {
      waited += slice;
      tick();
      continue;
    }
    if (r == 0) timed_out = true;
    if (r <= 0) return false;
    waited = 0;
    const ssize_t n = ::read(fd, p + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += size_t(n);
  }
  return true;
}

// How long the parser may go without sending anything: 60 s, plus 1 s per 20 MB of input (a parser in a
// loop on a malformed header is stopped); MIPCAST_READER_TIMEOUT (seconds) overrides.
int idle_timeout_ms(const std::string& path) {
  if (const char* env = std::getenv("MIPCAST_READER_TIMEOUT")) return std::max(1, std::atoi(env)) * 1000;
  std::error_code ec;
  uintmax_t bytes = 0;
  if (std::filesystem::is_directory(path, ec)) {
    for (const auto& e : std::filesystem::directory_iterator(path, ec))
      if (e.is_regular_file(ec)) bytes += e.file_size(ec);
  } else {
    bytes = std::filesystem::file_size(path, ec);
    if (ec) bytes = 0;
  }
  return int(std::min<uintmax_t>(60000 + bytes / 20000, 3600000));
}

// Chunks of the voxels go through the shared memory file: the child releases the pages of each chunk of its
// volume once written, the parent the file's pages of each chunk once read into its own, so that the two hold
// about one volume between them.
constexpr size_t kChunk = size_t(8) << 20;

// Releases the pages wholly inside [p, p + size) of the child's volume (it is not read again).
void release(char* p, size_t size) {
  const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  const uintptr_t a = (uintptr_t(p) + page - 1) / page * page, b = (uintptr_t(p) + size) / page * page;
  if (b > a) ::madvise(reinterpret_cast<void*>(a), b - a, MADV_DONTNEED);
}

bool write_shared(int fd, char* p, size_t size) {
  for (size_t done = 0; done < size;) {
    const size_t n = std::min(kChunk, size - done);
    for (size_t k = 0; k < n;) {
      const ssize_t w = ::pwrite(fd, p + done + k, n - k, off_t(done + k));
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) return false;
      k += size_t(w);
    }
    release(p + done, n);
    done += n;
  }
  return true;
}

// The voxels of `raw` (its size given, its storage reserved but not yet touched), a chunk at a time: the chunk's
// pages come in as it is read, and the file's go.
bool read_shared(int fd, std::vector<uint16_t>& raw, size_t voxels) {
  const size_t size = voxels * sizeof(uint16_t);
  struct stat st {};
  if (::fstat(fd, &st) != 0 || uint64_t(st.st_size) != size) return false;
  for (size_t done = 0; done < size;) {
    const size_t n = std::min(kChunk, size - done);
    raw.resize((done + n) / sizeof(uint16_t));  // within the reserved storage: it does not move
    char* p = reinterpret_cast<char*>(raw.data());
    for (size_t k = 0; k < n;) {
      const ssize_t r = ::pread(fd, p + done + k, n - k, off_t(done + k));
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) return false;
      k += size_t(r);
    }
    ::fallocate(fd, FALLOC_FL_PUNCH_HOLE | FALLOC_FL_KEEP_SIZE, off_t(done), off_t(n));
    done += n;
  }
  return true;
}

}  // namespace

Loaded run_isolated(const std::string& path, const std::string& what, const LoadOptions& opt,
                    const std::function<Loaded()>& read) {
  return run_isolated(path, what, opt, [&](VoxelPlan&) { return read(); });
}

namespace {
// In a reader child only (a process of its own, which exits once the reader is done): the shared word its reports go
// to, in millionths.
std::atomic<uint32_t>* child_progress = nullptr;
}  // namespace

const std::function<void(double)>& reader_progress(const LoadOptions& opt) {
  static const std::function<void(double)> to_parent = [](double f) {
    if (child_progress) child_progress->store(uint32_t(std::clamp(f, 0.0, 1.0) * 1e6), std::memory_order_relaxed);
  };
  return child_progress ? to_parent : opt.progress;
}

Loaded run_isolated(const std::string& path, const std::string& what, const LoadOptions& opt,
                    const std::function<Loaded(VoxelPlan&)>& read) {
  // The readers run here read through the ITK module: it is loaded before the fork, not in the child.
  itk_module(path);
  VoxelPlan plan;
  if (!opt.isolate) {
    Loaded l = read(plan);
    if (!plan.file.empty()) read_voxel_plan(plan, l, opt);
    return l;
  }
  int fds[2];
  if (::pipe(fds) != 0) throw Error(path + ": cannot start the reader: " + std::strerror(errno));
  const int shared = ::memfd_create("mipcast-volume", MFD_CLOEXEC);  // -1: the voxels come through the pipe
  // The child's reports of its progress, read here while waiting.
  void* word = opt.progress ? ::mmap(nullptr, sizeof(std::atomic<uint32_t>), PROT_READ | PROT_WRITE,
                                     MAP_SHARED | MAP_ANONYMOUS, -1, 0)
                            : MAP_FAILED;
  auto* progress = word == MAP_FAILED ? nullptr : new (word) std::atomic<uint32_t>(0);
  struct Unmap {
    void* p;
    ~Unmap() {
      if (p != MAP_FAILED) ::munmap(p, sizeof(std::atomic<uint32_t>));
    }
  } unmap_word{word};
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    if (shared >= 0) ::close(shared);
    throw Error(path + ": cannot start the reader: " + std::strerror(errno));
  }
  if (pid == 0) {  // child
    child_progress = progress;
    ::close(fds[0]);
    ::signal(SIGPIPE, SIG_IGN);
    // What a parser prints on its way down (an assertion message) is not for the user: the parent reports.
    const int devnull = ::open("/dev/null", O_WRONLY);
    if (devnull >= 0) ::dup2(devnull, STDERR_FILENO);
    std::string msg;
    Loaded l;
    try {
      l = read(plan);
      msg = plan.file.empty() ? message('V', encode(l)) : message('P', encode(l) + encode(plan));
      if (shared >= 0 && plan.file.empty() &&
          !write_shared(shared, reinterpret_cast<char*>(l.volume.raw.data()), l.volume.raw.size() * sizeof(uint16_t)))
        msg = message('E', path + ": cannot hand the volume over: " + std::strerror(errno));
    } catch (const MemoryError& e) {  // the parent may go out of core
      msg = message('M', e.what());
    } catch (const Error& e) {
      msg = message('E', e.what());
    } catch (const std::bad_alloc&) {
      msg = message('E', path + ": out of memory while reading");
    } catch (const std::exception& e) {
      msg = message('E', path + ": " + e.what());
    }
    bool ok = write_all(fds[1], msg.data(), msg.size());
    if (ok && msg[0] == 'V' && shared < 0)
      ok = write_all(fds[1], reinterpret_cast<const char*>(l.volume.raw.data()), l.volume.raw.size() * 2);
    ::_exit(ok ? 0 : 3);
  }
  ::close(fds[1]);
  // Read the whole answer before looking at how the child ended (it exits once all is written).
  const int idle_ms = idle_timeout_ms(path);
  bool timed_out = false;
  char head[9];
  std::string body;
  Loaded l;
  uint32_t reported = 0;
  const auto tick = [&] {
    const uint32_t now = progress ? progress->load(std::memory_order_relaxed) : 0;
    if (now != reported) opt.progress(double(reported = now) / 1e6);
  };
  bool complete = read_all(fds[0], head, sizeof head, idle_ms, timed_out, progress ? tick : std::function<void()>());
  if (progress) tick();  // the child's last report
  uint64_t len = 0;
  if (complete) {
    std::memcpy(&len, head + 1, sizeof len);
    complete = len < (uint64_t(1) << 24) && (body.resize(len), read_all(fds[0], body.data(), len, idle_ms, timed_out));
  }
  std::string decode_error;
  if (complete && head[0] == 'P') {
    try {
      In in{body};
      l = decode(in);
      decode(in, plan);
    } catch (const Error& e) {
      decode_error = e.what();
    }
  }
  if (complete && head[0] == 'V') {
    try {
      In in{body};
      l = decode(in);
      if (shared >= 0) {
        check_dims(path, l.volume.dims, sizeof(uint16_t), opt.memory_limit);
        l.volume.raw.reserve(l.volume.voxel_count());
        complete = read_shared(shared, l.volume.raw, l.volume.voxel_count());
      } else {
        l.volume.allocate(path, opt.memory_limit);
        complete =
            read_all(fds[0], reinterpret_cast<char*>(l.volume.raw.data()), l.volume.raw.size() * 2, idle_ms, timed_out);
      }
    } catch (const Error& e) {
      decode_error = e.what();
    }
  }
  if (timed_out) ::kill(pid, SIGKILL);
  ::close(fds[0]);
  if (shared >= 0) ::close(shared);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (timed_out)
    throw Error(path + ": malformed file: the " + what + " parser did not finish within " +
                std::to_string(idle_ms / 1000) + " s");
  if (WIFSIGNALED(status))
    throw Error(path + ": malformed file: the " + what + " parser stopped with signal " +
                std::to_string(WTERMSIG(status)) + " (" + strsignal(WTERMSIG(status)) + ")");
  if (!decode_error.empty()) throw Error(path + ": " + decode_error);
  if (!complete || !WIFEXITED(status) || WEXITSTATUS(status) != 0)
    throw Error(path + ": malformed file: the " + what + " parser failed");
  if (head[0] == 'E') throw Error(body);
  if (head[0] == 'M') throw MemoryError(body);
  if (head[0] == 'P') read_voxel_plan(plan, l, opt);  // mipcast's own code reads the voxels, here
  return l;
}

}  // namespace mipcast
