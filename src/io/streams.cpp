// Compressed voxel streams checked to their end before a third-party reader trusts them.
#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <cerrno>
#include <cstring>
#include <vector>

#include "mipcast/error.hpp"
#include "readers.hpp"

namespace mipcast {

uint64_t inflated_size(const std::string& file, uint64_t start, const std::string& kind) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(file + ": cannot open: " + std::strerror(errno));
  z_stream z{};
  struct Close {
    int fd;
    z_stream& z;
    ~Close() {
      inflateEnd(&z);
      ::close(fd);
    }
  } close_fd{fd, z};
  // 32 + 15: a zlib or a gzip header, told apart by inflate itself.
  if (inflateInit2(&z, 32 + 15) != Z_OK) throw Error(file + ": cannot start the " + kind + " decoder");
  std::vector<unsigned char> in(1 << 20), out(1 << 20);
  uint64_t at = start, total = 0;
  bool ended = false;  // the last stream ended (gzip files may hold several, one after the other)
  for (;;) {
    if (z.avail_in == 0) {
      ssize_t n;
      do n = ::pread(fd, in.data(), in.size(), off_t(at));
      while (n < 0 && errno == EINTR);
      if (n < 0) throw Error(file + ": cannot read: " + std::strerror(errno));
      if (n == 0) break;
      at += uint64_t(n);
      z.next_in = in.data();
      z.avail_in = unsigned(n);
    }
    if (ended) {  // another gzip member follows, or the stream is done
      if (kind != "gzip" || z.next_in[0] != 0x1f) break;
      inflateReset(&z);
      ended = false;
    }
    z.next_out = out.data();
    z.avail_out = unsigned(out.size());
    const int code = inflate(&z, Z_NO_FLUSH);
    total += out.size() - z.avail_out;
    if (code == Z_STREAM_END) {
      ended = true;
    } else if (code != Z_OK && code != Z_BUF_ERROR) {
      throw Error(file + ": corrupt " + kind + " data after " + std::to_string(total) +
                  " decompressed bytes: " + (z.msg ? z.msg : "inflate failed"));
    }
  }
  if (!ended)
    throw Error(file + ": cut short: its " + kind + " stream ends after " + std::to_string(total) +
                " decompressed bytes, without its end marker");
  return total;
}

void check_inflated_size(const std::string& file, uint64_t start, const std::string& kind, uint64_t declared,
                         bool at_least) {
  const uint64_t got = inflated_size(file, start, kind);
  if (got < declared)
    throw Error(file + ": cut short: its " + kind + " data decompress to " + std::to_string(got) +
                " bytes, but the header declares " + std::to_string(declared));
  if (got > declared && !at_least)
    throw Error(file + ": malformed file: its " + kind + " data decompress to " + std::to_string(got) +
                " bytes, more than the " + std::to_string(declared) + " the header declares");
}

}  // namespace mipcast
