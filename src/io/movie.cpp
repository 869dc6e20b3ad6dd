// Movie outputs, written by the movie module (src/io/movie_codecs.cpp), loaded on the first open().
#include "mipcast/movie.hpp"

#include <algorithm>
#include <filesystem>

#include "mipcast/error.hpp"
#include "movie_impl.hpp"

namespace fs = std::filesystem;

namespace mipcast {

bool movie_format(const std::string& path, MovieFormat& format) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  if (ext == ".mp4")
    format = MovieFormat::Mp4;
  else if (ext == ".webm")
    format = MovieFormat::WebM;
  else if (ext == ".gif")
    format = MovieFormat::Gif;
  else if (ext == ".webp")
    format = MovieFormat::WebP;
  else
    return false;
  return true;
}

const char* movie_format_name(MovieFormat format) {
  switch (format) {
    case MovieFormat::Mp4:
      return "MP4";
    case MovieFormat::WebM:
      return "WebM";
    case MovieFormat::Gif:
      return "GIF";
    case MovieFormat::WebP:
      return "WebP";
  }
  return "?";
}

void check_fps(int fps) {
  if (fps < 1 || fps > 120) throw Error("fps", "must be in 1..120");
}

MovieWriter::MovieWriter() = default;
MovieWriter::~MovieWriter() = default;

void MovieWriter::open(const std::string& path, int width, int height, int fps) {
  MovieFormat format;
  if (!movie_format(path, format)) throw Error(path + ": not a movie name (.mp4, .webm, .gif or .webp)");
  if (width < 1 || height < 1) throw Error(path + ": empty frames");
  check_fps(fps);
  impl_.reset();
  const auto& module = reinterpret_cast<const MovieModule&>(module_entry("movie", path));
  impl_ = module.open(path, width, height, fps, format);
}

void MovieWriter::add_frame(const std::vector<uint8_t>& gray) {
  if (!impl_ || impl_->finished) throw Error("movie: add_frame without open");
  if (gray.size() != size_t(impl_->width) * size_t(impl_->height))
    throw Error(impl_->path + ": frame of " + std::to_string(gray.size()) + " pixels, expected " +
                std::to_string(impl_->width) + "x" + std::to_string(impl_->height));
  impl_->add(gray);
  ++impl_->frames;
}

void MovieWriter::add_frame_rgb(const std::vector<uint8_t>& rgb) {
  if (!impl_ || impl_->finished) throw Error("movie: add_frame_rgb without open");
  if (rgb.size() != size_t(impl_->width) * size_t(impl_->height) * 3)
    throw Error(impl_->path + ": colour frame of " + std::to_string(rgb.size() / 3) + " pixels, expected " +
                std::to_string(impl_->width) + "x" + std::to_string(impl_->height));
  impl_->add_rgb(rgb);
  ++impl_->frames;
}

void MovieWriter::finish() {
  if (!impl_ || impl_->finished) throw Error("movie: finish without open");
  if (impl_->frames == 0) throw Error(impl_->path + ": a movie needs at least one frame");
  impl_->finished = true;
  impl_->finish();
}

std::string MovieWriter::encoder() const { return impl_ ? impl_->encoder : ""; }
int MovieWriter::coded_width() const { return impl_ ? impl_->coded_width : 0; }
int MovieWriter::coded_height() const { return impl_ ? impl_->coded_height : 0; }

}  // namespace mipcast
