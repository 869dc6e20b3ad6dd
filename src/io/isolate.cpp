#include "isolate.hpp"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <exception>
#include <type_traits>

#include "mipcast/error.hpp"

namespace mipcast {

namespace {

std::atomic<bool> isolation{true};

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
}

std::string encode(const Loaded& l) {  // after the status byte 'V'
  Out o;
  o.s = "V";
  fields(o, l);
  o.pod(uint64_t(l.info.warnings.size()));
  for (const auto& w : l.info.warnings) o.str(w);
  o.pod(uint64_t(l.volume.raw.size()));
  o.s.append(reinterpret_cast<const char*>(l.volume.raw.data()), l.volume.raw.size() * sizeof(uint16_t));
  return o.s;
}

Loaded decode(const std::string& s, size_t start) {
  In in{s, start};
  Loaded l;
  fields(in, l);
  uint64_t nw = 0, n = 0;
  in.pod(nw);
  if (nw > 1000) throw Error("reader child: inconsistent message");
  l.info.warnings.resize(nw);
  for (auto& w : l.info.warnings) in.str(w);
  in.pod(n);
  if (n != l.volume.voxel_count()) throw Error("reader child: inconsistent volume");
  in.need(n * sizeof(uint16_t));
  l.volume.raw.resize(n);
  std::memcpy(l.volume.raw.data(), s.data() + in.at, n * sizeof(uint16_t));
  return l;
}

bool write_all(int fd, const std::string& s) {
  size_t done = 0;
  while (done < s.size()) {
    const ssize_t n = ::write(fd, s.data() + done, s.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += size_t(n);
  }
  return true;
}

}  // namespace

void set_reader_isolation(bool on) { isolation = on; }

Loaded run_isolated(const std::string& path, const std::string& what, const std::function<Loaded()>& read) {
  if (!isolation) return read();
  int fds[2];
  if (::pipe(fds) != 0) throw Error(path + ": cannot start the reader: " + std::strerror(errno));
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    throw Error(path + ": cannot start the reader: " + std::strerror(errno));
  }
  if (pid == 0) {  // child: one status byte ('V' volume or 'E' error message), then the payload
    ::close(fds[0]);
    ::signal(SIGPIPE, SIG_IGN);
    std::string msg;
    try {
      msg = encode(read());
    } catch (const Error& e) {
      msg = std::string("E").append(e.what());
    } catch (const std::bad_alloc&) {
      msg = std::string("E").append(path).append(": out of memory while reading");
    } catch (const std::exception& e) {
      msg = std::string("E").append(path).append(": ").append(e.what());
    }
    ::_exit(write_all(fds[1], msg) ? 0 : 3);
  }
  ::close(fds[1]);
  std::string msg;
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fds[0], buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    msg.append(buf, size_t(n));
  }
  ::close(fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (WIFSIGNALED(status))
    throw Error(path + ": malformed file: the " + what + " parser stopped with signal " +
                std::to_string(WTERMSIG(status)) + " (" + strsignal(WTERMSIG(status)) + ")");
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0 || msg.empty())
    throw Error(path + ": malformed file: the " + what + " parser failed");
  if (msg[0] == 'E') throw Error(msg.substr(1));
  return decode(msg, 1);
}

}  // namespace mipcast
