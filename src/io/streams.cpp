// Compressed voxel streams: checked to their end before a third-party reader trusts them, and decompressed once
// into an uncompressed twin of the file when the volume goes out of core.
#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <vector>

#include "mipcast/error.hpp"
#include "readers.hpp"

namespace fs = std::filesystem;

namespace mipcast {

Inflater::Inflater(const std::string& file, uint64_t start, const std::string& kind)
    : file_(file), kind_(kind), start_(start), in_(1 << 20) {
  fd_ = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) throw Error(file + ": cannot open: " + std::strerror(errno));
  z_ = std::make_unique<z_stream>();
  // 32 + 15: a zlib or a gzip header, told apart by inflate itself.
  if (inflateInit2(z_.get(), 32 + 15) != Z_OK) {
    ::close(fd_);
    throw Error(file + ": cannot start the " + kind + " decoder");
  }
  at_ = start_;
}

Inflater::~Inflater() {
  inflateEnd(z_.get());
  ::close(fd_);
}

void Inflater::rewind() {
  inflateReset(z_.get());
  z_->avail_in = 0;
  at_ = start_;
  total_ = 0;
  ended_ = false;
}

size_t Inflater::some(unsigned char* p, size_t n) {
  for (;;) {
    if (z_->avail_in == 0) {
      ssize_t got;
      do got = ::pread(fd_, in_.data(), in_.size(), off_t(at_));
      while (got < 0 && errno == EINTR);
      if (got < 0) throw Error(file_ + ": cannot read: " + std::strerror(errno));
      if (got == 0) {
        if (!ended_)
          throw Error(file_ + ": cut short: its " + kind_ + " stream ends after " + std::to_string(total_) +
                      " decompressed bytes, without its end marker");
        return 0;
      }
      at_ += uint64_t(got);
      z_->next_in = in_.data();
      z_->avail_in = unsigned(got);
    }
    if (ended_) {  // another gzip member follows, or the stream is done (what follows a zlib stream is not data)
      if (kind_ != "gzip" || z_->next_in[0] != 0x1f) return 0;
      inflateReset(z_.get());
      ended_ = false;
    }
    z_->next_out = p;
    z_->avail_out = unsigned(std::min<size_t>(n, 1u << 30));
    const int code = inflate(z_.get(), Z_NO_FLUSH);
    const size_t got = std::min<size_t>(n, 1u << 30) - z_->avail_out;
    total_ += got;
    if (code == Z_STREAM_END)
      ended_ = true;
    else if (code != Z_OK && code != Z_BUF_ERROR)
      throw Error(file_ + ": corrupt " + kind_ + " data after " + std::to_string(total_) +
                  " decompressed bytes: " + (z_->msg ? z_->msg : "inflate failed"));
    if (got > 0) return got;
  }
}

uint64_t Inflater::read(char* p, uint64_t n) {
  std::vector<unsigned char> skip;
  if (!p) skip.resize(size_t(std::min<uint64_t>(n, 1 << 20)));
  uint64_t done = 0;
  while (done < n) {
    const size_t want = size_t(std::min<uint64_t>(n - done, p ? uint64_t(1) << 30 : skip.size()));
    const size_t got = some(p ? reinterpret_cast<unsigned char*>(p + done) : skip.data(), want);
    if (got == 0) break;
    done += got;
  }
  return done;
}

namespace {

/// Decompresses the stream of `file` from `start` to its end, handing each piece to `sink`; returns the byte count.
template <class Sink>
uint64_t inflate_stream(const std::string& file, uint64_t start, const std::string& kind, const Sink& sink) {
  Inflater z(file, start, kind);
  std::vector<unsigned char> out(1 << 20);
  uint64_t total = 0;
  for (size_t got; (got = z.some(out.data(), out.size())) > 0;) {
    sink(out.data(), got);
    total += got;
  }
  return total;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  if (s.size() < suffix.size()) return false;
  return std::equal(suffix.rbegin(), suffix.rend(), s.rbegin(),
                    [](char a, char b) { return std::tolower((unsigned char)a) == b; });
}

void trim(std::string& t) {
  t.erase(0, t.find_first_not_of(" \t"));
  t.erase(t.find_last_not_of(" \t") + 1);
}

}  // namespace

HeaderFields read_header(const std::string& path, bool nrrd) {
  HeaderFields h;
  std::ifstream f(path, std::ios::binary);
  std::string line;
  while (h.lines.size() < 10000 && std::getline(f, line)) {
    const auto at = f.tellg();  // -1 after a last line without a newline: the end of the file
    std::error_code ec;
    h.end = at >= 0 ? uint64_t(at) : uint64_t(fs::file_size(path, ec));
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (nrrd && line.empty()) {
      h.complete = true;
      break;
    }
    h.lines.push_back(line);
    const size_t sep = line.find(nrrd ? ':' : '=');
    if (sep == std::string::npos || (nrrd && line[0] == '#')) {
      h.fields.emplace_back("", "");
      continue;
    }
    std::string key = line.substr(0, sep), value = line.substr(sep + 1 + (nrrd && line[sep + 1] == '='));
    trim(key), trim(value);
    h.fields.emplace_back(key, value);
    if (!nrrd && key == "ElementDataFile") {
      h.complete = true;
      break;
    }
  }
  if (nrrd && !h.complete && f.eof() && !h.lines.empty()) h.complete = true;  // a detached header ends with its file
  return h;
}

uint64_t inflated_size(const std::string& file, uint64_t start, const std::string& kind) {
  return inflate_stream(file, start, kind, [](const unsigned char*, size_t) {});
}

bool compressed_voxels(const std::string& path) {
  if (ends_with(path, ".nii.gz")) return true;
  const bool nrrd = ends_with(path, ".nrrd") || ends_with(path, ".nhdr");
  if (!nrrd && !ends_with(path, ".mha") && !ends_with(path, ".mhd")) return false;
  for (const auto& [key, value] : read_header(path, nrrd).fields)
    if ((nrrd && key == "encoding" && (value == "gzip" || value == "gz")) ||
        (!nrrd && key == "CompressedData" && (value == "True" || value == "true")))
      return true;
  return false;
}

bool uncompressed_voxels(const std::string& path) {
  if (ends_with(path, ".nii")) return true;
  const bool nrrd = ends_with(path, ".nrrd") || ends_with(path, ".nhdr");
  if (!nrrd && !ends_with(path, ".mha") && !ends_with(path, ".mhd")) return false;
  const HeaderFields h = read_header(path, nrrd);
  if (!h.complete) return false;
  bool raw = !nrrd;
  for (const auto& [key, value] : h.fields) {
    if (nrrd && key == "encoding") raw = value == "raw";
    if (!nrrd && key == "CompressedData") raw = value != "True" && value != "true";
  }
  return raw;
}

std::unique_ptr<Twin> decompressed_twin(const std::string& path, const std::string& dir) {
  if (!compressed_voxels(path)) return nullptr;
  const bool nifti = ends_with(path, ".nii.gz"), nrrd = ends_with(path, ".nrrd") || ends_with(path, ".nhdr");
  static std::atomic<int> count{0};
  const std::string base =
      (fs::absolute(dir) / (".mipcast-twin-" + std::to_string(::getpid()) + "-" + std::to_string(count++))).string();
  auto twin = std::make_unique<Twin>();
  std::string file = path, header;
  uint64_t start = 0;
  if (!nifti) {  // a detached header of the same fields, but uncompressed voxels in the data file
    const HeaderFields h = read_header(path, nrrd);
    if (!h.complete) return nullptr;
    std::ostringstream out;
    bool detached = false;
    const std::string data = base + ".raw";
    for (size_t i = 0; i < h.lines.size(); ++i) {
      const auto& [key, value] = h.fields[i];
      if (key == "line skip" || key == "lineskip" || key == "HeaderSize" || value == "LIST" ||
          value.find('%') != std::string::npos)
        return nullptr;  // left to the whole load
      if (key == "data file" || key == "datafile" || key == "ElementDataFile") {
        detached = value != "LOCAL";
        if (detached) file = (fs::path(path).parent_path() / value).string();
        out << key << (nrrd ? ": " : " = ") << data << "\n";
      } else if (key == "encoding") {
        out << "encoding: raw\n";
      } else if (key == "CompressedData") {
        out << "CompressedData = False\n";
      } else if (key != "CompressedDataSize") {
        out << h.lines[i] << "\n";
      }
    }
    if (nrrd && !detached) out << "data file: " << data << "\n";
    if (!detached) start = h.end;
    header = out.str();
    twin->header = std::make_unique<ScratchFile>(base + (nrrd ? ".nhdr" : ".mhd"));
    twin->data = std::make_unique<ScratchFile>(data);
  } else {
    twin->data = std::make_unique<ScratchFile>(base + ".nii");
  }
  if (twin->header) {
    std::ofstream f(twin->header->path(), std::ios::binary);
    f << header;
    if (!f.flush()) throw Error(twin->header->path() + ": cannot write: " + std::strerror(errno));
  }
  const std::string& data = twin->data->path();
  const int fd = ::open(data.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) throw Error(data + ": cannot create: " + std::strerror(errno));
  struct Close {
    int fd;
    ~Close() { ::close(fd); }
  } close_fd{fd};
  inflate_stream(file, start, nifti || nrrd ? "gzip" : "zlib", [&](const unsigned char* p, size_t n) {
    for (size_t done = 0; done < n;) {
      const ssize_t w = ::write(fd, p + done, n - done);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) throw Error(data + ": cannot write: " + std::strerror(errno));
      done += size_t(w);
    }
  });
  return twin;
}

void check_inflated_size(const std::string& file, uint64_t start, const std::string& kind, uint64_t declared) {
  const uint64_t got = inflated_size(file, start, kind);
  if (got < declared)
    throw Error(file + ": cut short: its " + kind + " data decompress to " + std::to_string(got) +
                " bytes, but the header declares " + std::to_string(declared));
  if (got > declared)
    throw Error(file + ": malformed file: its " + kind + " data decompress to " + std::to_string(got) +
                " bytes, more than the " + std::to_string(declared) + " the header declares");
}

}  // namespace mipcast
