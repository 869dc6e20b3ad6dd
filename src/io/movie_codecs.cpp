// The movie module (src/io/module.hpp): MP4 and WebM through FFmpeg's libavcodec/libavformat, looping GIF through
// giflib, looping animated WebP through libwebp's WebPAnimEncoder. Each writes into an AtomicFile, renamed by finish().
#include <gif_lib.h>
#include <sys/stat.h>
#include <unistd.h>
#include <webp/encode.h>
#include <webp/mux.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>

#include "mipcast/error.hpp"
#include "movie_impl.hpp"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/opt.h>
}

namespace mipcast {

namespace {

std::string av_error(int err) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {0};
  av_strerror(err, buf, sizeof buf);
  return buf;
}

/// MP4 (H.264 with libx264, else MPEG-4 part 2) and WebM (VP9 with libvpx, else VP8), 4:2:0, limited range.
class FfmpegMovie : public MovieWriter::Impl {
 public:
  FfmpegMovie(const std::string& path, int w, int h, int fps, MovieFormat format) : Impl(path, w, h, fps) {
    av_log_set_level(AV_LOG_QUIET);  // errors are reported as one mipcast line
    const bool mp4 = format == MovieFormat::Mp4;
    // H.264 4:2:0 needs even sizes (its cropping is in steps of 2 too): pad MP4 frames. VP9 takes odd sizes.
    coded_width = mp4 ? (w + 1) / 2 * 2 : w;
    coded_height = mp4 ? (h + 1) / 2 * 2 : h;
    const AVOutputFormat* of = av_guess_format(mp4 ? "mp4" : "webm", nullptr, nullptr);
    if (!of || avformat_alloc_output_context2(&fmt_, of, nullptr, nullptr) < 0 || !fmt_)
      throw Error(path + ": this FFmpeg has no " + std::string(mp4 ? "MP4" : "WebM") + " muxer");
    const int kBuffer = 1 << 16;
    auto* buf = static_cast<unsigned char*>(av_malloc(kBuffer));
    if (!buf) throw Error(path + ": out of memory");
    io_ = avio_alloc_context(buf, kBuffer, 1, this, nullptr, &FfmpegMovie::write_cb, &FfmpegMovie::seek_cb);
    if (!io_) {
      av_free(buf);
      throw Error(path + ": out of memory");
    }
    fmt_->pb = io_;
    fmt_->flags |= AVFMT_FLAG_CUSTOM_IO;

    const AVCodec* codec = nullptr;
    if (mp4) {
      codec = avcodec_find_encoder_by_name("libx264");
      encoder = "libx264 (H.264)";
      if (!codec) codec = avcodec_find_encoder(AV_CODEC_ID_MPEG4), encoder = "mpeg4 (MPEG-4 part 2)";
    } else {
      codec = avcodec_find_encoder_by_name("libvpx-vp9");
      encoder = "libvpx-vp9 (VP9)";
      if (!codec) codec = avcodec_find_encoder_by_name("libvpx"), encoder = "libvpx (VP8)";
    }
    if (!codec)
      throw Error(path + ": this FFmpeg has no " + std::string(mp4 ? "H.264 or MPEG-4" : "VP9 or VP8") + " encoder");
    stream_ = avformat_new_stream(fmt_, nullptr);
    ctx_ = avcodec_alloc_context3(codec);
    frame_ = av_frame_alloc();
    pkt_ = av_packet_alloc();
    if (!stream_ || !ctx_ || !frame_ || !pkt_) throw Error(path + ": out of memory");
    ctx_->width = coded_width;
    ctx_->height = coded_height;
    ctx_->pix_fmt = AV_PIX_FMT_YUV420P;
    ctx_->color_range = AVCOL_RANGE_MPEG;
    ctx_->time_base = AVRational{1, fps};
    ctx_->framerate = AVRational{fps, 1};
    ctx_->gop_size = std::max(fps, 1) * 2;
    // One encoder thread: the command renders on the other cores while this one encodes.
    ctx_->thread_count = 1;
    if (fmt_->oformat->flags & AVFMT_GLOBALHEADER) ctx_->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    AVDictionary* opts = nullptr;
    const std::string name = codec->name;
    if (name == "libx264") {
      av_dict_set(&opts, "preset", "veryfast", 0);
      av_dict_set(&opts, "crf", "18", 0);
    } else if (name == "libvpx-vp9") {
      av_dict_set(&opts, "deadline", "realtime", 0);
      av_dict_set(&opts, "cpu-used", "8", 0);
      av_dict_set(&opts, "crf", "24", 0);
      av_dict_set(&opts, "b", "0", 0);
    } else if (name == "libvpx") {
      av_dict_set(&opts, "deadline", "realtime", 0);
      av_dict_set(&opts, "cpu-used", "8", 0);
      av_dict_set(&opts, "crf", "8", 0);
      ctx_->bit_rate = int64_t(coded_width) * coded_height * fps / 2;
    } else {  // mpeg4: constant quality
      ctx_->flags |= AV_CODEC_FLAG_QSCALE;
      ctx_->global_quality = FF_QP2LAMBDA * 3;
    }
    int err = avcodec_open2(ctx_, codec, &opts);
    av_dict_free(&opts);
    if (err < 0) throw Error(path + ": cannot start the " + name + " encoder: " + av_error(err));
    if ((err = avcodec_parameters_from_context(stream_->codecpar, ctx_)) < 0) throw Error(path + ": " + av_error(err));
    stream_->time_base = ctx_->time_base;
    stream_->avg_frame_rate = ctx_->framerate;
    if ((err = avformat_write_header(fmt_, nullptr)) < 0) fail("cannot write the header: " + av_error(err));
    frame_->format = ctx_->pix_fmt;
    frame_->width = coded_width;
    frame_->height = coded_height;
    if ((err = av_frame_get_buffer(frame_, 0)) < 0) throw Error(path + ": " + av_error(err));
    for (int g = 0; g < 256; ++g) luma_[size_t(g)] = uint8_t(16 + (g * 219 + 127) / 255);  // to limited range
  }

  ~FfmpegMovie() override {
    av_packet_free(&pkt_);
    av_frame_free(&frame_);
    avcodec_free_context(&ctx_);
    if (fmt_) avformat_free_context(fmt_);
    if (io_) av_freep(&io_->buffer);
    avio_context_free(&io_);
  }

  void add(const std::vector<uint8_t>& gray) override {
    int err = av_frame_make_writable(frame_);
    if (err < 0) throw Error(path + ": " + av_error(err));
    for (int r = 0; r < coded_height; ++r) {
      const uint8_t* src = gray.data() + size_t(std::min(r, height - 1)) * size_t(width);
      uint8_t* y = frame_->data[0] + size_t(r) * size_t(frame_->linesize[0]);
      for (int c = 0; c < width; ++c) y[c] = luma_[src[c]];
      for (int c = width; c < coded_width; ++c) y[c] = y[width - 1];  // padding: repeat the last column
    }
    for (int p = 1; p < 3; ++p)
      for (int r = 0; r < (coded_height + 1) / 2; ++r)
        std::memset(frame_->data[p] + size_t(r) * size_t(frame_->linesize[p]), 128, size_t(coded_width + 1) / 2);
    frame_->pts = frames;
    if ((err = avcodec_send_frame(ctx_, frame_)) < 0) fail("encoding failed: " + av_error(err));
    drain();
  }

  void add_rgb(const std::vector<uint8_t>& rgb) override {
    int err = av_frame_make_writable(frame_);
    if (err < 0) throw Error(path + ": " + av_error(err));
    // BT.601, limited range, in integers; chroma the mean of each 2x2 (padding repeats the last row and column).
    auto px = [&](int c, int r) {
      return rgb.data() + (size_t(std::min(r, height - 1)) * size_t(width) + size_t(std::min(c, width - 1))) * 3;
    };
    for (int r = 0; r < coded_height; ++r) {
      uint8_t* y = frame_->data[0] + size_t(r) * size_t(frame_->linesize[0]);
      for (int c = 0; c < coded_width; ++c) {
        const uint8_t* p = px(c, r);
        y[c] = uint8_t(16 + ((66 * p[0] + 129 * p[1] + 25 * p[2] + 128) >> 8));
      }
    }
    for (int r = 0; r < (coded_height + 1) / 2; ++r) {
      uint8_t* u = frame_->data[1] + size_t(r) * size_t(frame_->linesize[1]);
      uint8_t* v = frame_->data[2] + size_t(r) * size_t(frame_->linesize[2]);
      for (int c = 0; c < (coded_width + 1) / 2; ++c) {
        int s[3] = {0, 0, 0};
        for (int j = 0; j < 4; ++j) {
          const uint8_t* p = px(2 * c + (j & 1), 2 * r + (j >> 1));
          for (int k = 0; k < 3; ++k) s[k] += p[k];
        }
        u[c] = uint8_t(128 + ((-38 * s[0] - 74 * s[1] + 112 * s[2] + 512) >> 10));
        v[c] = uint8_t(128 + ((112 * s[0] - 94 * s[1] - 18 * s[2] + 512) >> 10));
      }
    }
    frame_->pts = frames;
    if ((err = avcodec_send_frame(ctx_, frame_)) < 0) fail("encoding failed: " + av_error(err));
    drain();
  }

  void finish() override {
    int err = avcodec_send_frame(ctx_, nullptr);
    if (err < 0) fail("encoding failed: " + av_error(err));
    drain();
    if ((err = av_write_trailer(fmt_)) < 0) fail("cannot write the trailer: " + av_error(err));
    avio_flush(io_);
    if (io_->error < 0) fail("write failed: " + av_error(io_->error));
    file.commit();
  }

 private:
  void drain() {
    for (;;) {
      int err = avcodec_receive_packet(ctx_, pkt_);
      if (err == AVERROR(EAGAIN) || err == AVERROR_EOF) return;
      if (err < 0) fail("encoding failed: " + av_error(err));
      av_packet_rescale_ts(pkt_, ctx_->time_base, stream_->time_base);
      pkt_->stream_index = stream_->index;
      if ((err = av_interleaved_write_frame(fmt_, pkt_)) < 0) fail("write failed: " + av_error(err));
    }
  }

  static int write_cb(void* opaque, uint8_t* buf, int n) {
    auto* self = static_cast<FfmpegMovie*>(opaque);
    return self->write(buf, size_t(n)) ? n : AVERROR(EIO);
  }
  static int64_t seek_cb(void* opaque, int64_t offset, int whence) {
    const int fd = static_cast<FfmpegMovie*>(opaque)->file.fd();
    if (whence & AVSEEK_SIZE) {
      struct stat st;
      return fstat(fd, &st) == 0 ? int64_t(st.st_size) : AVERROR(errno);
    }
    const off_t r = lseek(fd, off_t(offset), whence & ~AVSEEK_FORCE);
    return r < 0 ? AVERROR(errno) : int64_t(r);
  }

  AVFormatContext* fmt_ = nullptr;
  AVIOContext* io_ = nullptr;
  AVStream* stream_ = nullptr;
  AVCodecContext* ctx_ = nullptr;
  AVFrame* frame_ = nullptr;
  AVPacket* pkt_ = nullptr;
  std::array<uint8_t, 256> luma_{};
};

/// GIF89a with a global palette of 256 grays (colour frames: a palette of their own) and the NETSCAPE2.0 extension:
/// loops forever.
class GifMovie : public MovieWriter::Impl {
 public:
  GifMovie(const std::string& path, int w, int h, int fps) : Impl(path, w, h, fps) {
    encoder = "giflib (LZW, 256 grays or 256 colours a frame)";
    coded_width = w;
    coded_height = h;
    if (w > 65535 || h > 65535) throw Error(path + ": GIF frames are at most 65535 pixels wide and high");
    int err = 0;
    gif_ = EGifOpen(this, &GifMovie::write_cb, &err);
    if (!gif_) throw Error(path + ": cannot start the GIF encoder: " + GifErrorString(err));
    EGifSetGifVersion(gif_, true);
    std::array<GifColorType, 256> grays;
    for (int g = 0; g < 256; ++g) grays[size_t(g)] = {GifByteType(g), GifByteType(g), GifByteType(g)};
    ColorMapObject* map = GifMakeMapObject(256, grays.data());
    if (!map) throw Error(path + ": out of memory");
    const int ok = EGifPutScreenDesc(gif_, w, h, 8, 0, map);
    GifFreeMapObject(map);  // the screen descriptor keeps a copy
    if (ok != GIF_OK) check(GIF_ERROR);
    static const char kApp[] = "NETSCAPE2.0";
    static const GifByteType kLoop[3] = {1, 0, 0};  // sub-block 1: repeat count 0 = forever
    check(EGifPutExtensionLeader(gif_, APPLICATION_EXT_FUNC_CODE));
    check(EGifPutExtensionBlock(gif_, 11, kApp));
    check(EGifPutExtensionBlock(gif_, 3, kLoop));
    check(EGifPutExtensionTrailer(gif_));
  }
  ~GifMovie() override {
    if (gif_) EGifCloseFile(gif_, nullptr);
  }

  void add(const std::vector<uint8_t>& gray) override {
    control();
    check(EGifPutImageDesc(gif_, 0, 0, width, height, false, nullptr));
    for (int r = 0; r < height; ++r)
      check(EGifPutLine(gif_, const_cast<GifPixelType*>(gray.data() + size_t(r) * size_t(width)), width));
  }

  void add_rgb(const std::vector<uint8_t>& rgb) override {
    // The frame's own palette of 256 colours (giflib's median cut), as a local colour map.
    const size_t n = size_t(width) * size_t(height);
    std::vector<GifByteType> red(n), green(n), blue(n), index(n);
    for (size_t i = 0; i < n; ++i) red[i] = rgb[3 * i], green[i] = rgb[3 * i + 1], blue[i] = rgb[3 * i + 2];
    std::array<GifColorType, 256> colours{};
    int count = 256;
    if (GifQuantizeBuffer(unsigned(width), unsigned(height), &count, red.data(), green.data(), blue.data(),
                          index.data(), colours.data()) != GIF_OK)
      fail("GIF colour quantisation failed");
    ColorMapObject* map = GifMakeMapObject(256, colours.data());
    if (!map) throw Error(path + ": out of memory");
    control();
    const int ok = EGifPutImageDesc(gif_, 0, 0, width, height, false, map);
    GifFreeMapObject(map);
    check(ok);
    for (int r = 0; r < height; ++r) check(EGifPutLine(gif_, index.data() + size_t(r) * size_t(width), width));
  }

  /// The frame's graphics control extension. Delays are in 1/100 s: frame i ends at round((i + 1) * 100 / fps), so
  /// the average rate is exact.
  void control() {
    GraphicsControlBlock gcb{};
    gcb.DisposalMode = DISPOSE_DO_NOT;
    gcb.UserInputFlag = false;
    gcb.DelayTime = int(std::lround(double(frames + 1) * 100 / fps) - std::lround(double(frames) * 100 / fps));
    gcb.TransparentColor = NO_TRANSPARENT_COLOR;
    GifByteType ext[4];
    EGifGCBToExtension(&gcb, ext);
    check(EGifPutExtension(gif_, GRAPHICS_EXT_FUNC_CODE, 4, ext));
  }

  void finish() override {
    int err = 0;
    const int ok = EGifCloseFile(gif_, &err);
    gif_ = nullptr;
    if (ok != GIF_OK) fail(std::string("GIF encoding failed: ") + GifErrorString(err));
    if (!write_error.empty()) fail("");
    file.commit();
  }

 private:
  void check(int rc) {
    if (rc != GIF_OK) fail(std::string("GIF encoding failed: ") + GifErrorString(gif_->Error));
  }
  static int write_cb(GifFileType* gif, const GifByteType* data, int n) {
    auto* self = static_cast<GifMovie*>(gif->UserData);
    return self->write(data, size_t(n)) ? n : 0;
  }
  GifFileType* gif_ = nullptr;
};

/// Animated WebP (lossless, looping forever) through WebPAnimEncoder, which keeps the encoded frames in
/// memory until finish().
class WebpMovie : public MovieWriter::Impl {
 public:
  WebpMovie(const std::string& path, int w, int h, int fps) : Impl(path, w, h, fps) {
    encoder = "libwebp WebPAnimEncoder (lossless)";
    coded_width = w;
    coded_height = h;
    if (w > WEBP_MAX_DIMENSION || h > WEBP_MAX_DIMENSION)
      throw Error(path + ": WebP frames are at most " + std::to_string(WEBP_MAX_DIMENSION) + " pixels wide and high");
    WebPAnimEncoderOptions ao;
    if (!WebPAnimEncoderOptionsInit(&ao)) throw Error(path + ": libwebp version mismatch");
    ao.anim_params.loop_count = 0;  // forever
    enc_ = WebPAnimEncoderNew(w, h, &ao);
    if (!enc_) throw Error(path + ": cannot start the WebP encoder");
    if (!WebPConfigInit(&config_) || !WebPConfigLosslessPreset(&config_, 1))
      throw Error(path + ": libwebp version mismatch");
    pic_ok_ = WebPPictureInit(&pic_);
    pic_.use_argb = 1;
    pic_.width = w;
    pic_.height = h;
    if (!pic_ok_ || !WebPPictureAlloc(&pic_)) throw Error(path + ": out of memory");
  }
  ~WebpMovie() override {
    WebPPictureFree(&pic_);
    if (enc_) WebPAnimEncoderDelete(enc_);
  }

  void add(const std::vector<uint8_t>& gray) override {
    for (int r = 0; r < height; ++r) {
      uint32_t* dst = pic_.argb + size_t(r) * size_t(pic_.argb_stride);
      const uint8_t* src = gray.data() + size_t(r) * size_t(width);
      for (int c = 0; c < width; ++c) dst[c] = 0xff000000u | uint32_t(src[c]) * 0x010101u;
    }
    if (!WebPAnimEncoderAdd(enc_, &pic_, timestamp(frames), &config_))
      fail(std::string("WebP encoding failed: ") + WebPAnimEncoderGetError(enc_));
  }

  void add_rgb(const std::vector<uint8_t>& rgb) override {
    for (int r = 0; r < height; ++r) {
      uint32_t* dst = pic_.argb + size_t(r) * size_t(pic_.argb_stride);
      const uint8_t* src = rgb.data() + size_t(r) * size_t(width) * 3;
      for (int c = 0; c < width; ++c)
        dst[c] = 0xff000000u | uint32_t(src[3 * c]) << 16 | uint32_t(src[3 * c + 1]) << 8 | src[3 * c + 2];
    }
    if (!WebPAnimEncoderAdd(enc_, &pic_, timestamp(frames), &config_))
      fail(std::string("WebP encoding failed: ") + WebPAnimEncoderGetError(enc_));
  }

  void finish() override {
    if (!WebPAnimEncoderAdd(enc_, nullptr, timestamp(frames), nullptr))
      fail(std::string("WebP encoding failed: ") + WebPAnimEncoderGetError(enc_));
    WebPData data;
    WebPDataInit(&data);
    if (!WebPAnimEncoderAssemble(enc_, &data))
      fail(std::string("WebP encoding failed: ") + WebPAnimEncoderGetError(enc_));
    const bool ok = write(data.bytes, data.size);
    WebPDataClear(&data);
    if (!ok) fail("");
    file.commit();
  }

 private:
  int timestamp(int64_t i) const { return int(std::lround(double(i) * 1000 / fps)); }
  WebPAnimEncoder* enc_ = nullptr;
  WebPConfig config_;
  WebPPicture pic_;
  bool pic_ok_ = false;
};

std::unique_ptr<MovieWriter::Impl> open_movie(const std::string& path, int width, int height, int fps,
                                              MovieFormat format) {
  switch (format) {
    case MovieFormat::Mp4:
    case MovieFormat::WebM:
      return std::make_unique<FfmpegMovie>(path, width, height, fps, format);
    case MovieFormat::Gif:
      return std::make_unique<GifMovie>(path, width, height, fps);
    case MovieFormat::WebP:
      return std::make_unique<WebpMovie>(path, width, height, fps);
  }
  throw Error(path + ": unknown movie format");
}

}  // namespace

}  // namespace mipcast

extern "C" MIPCAST_API const mipcast::ModuleHeader* mipcast_module_movie() {
  static const mipcast::MovieModule module{{MIPCAST_VERSION}, &mipcast::open_movie};
  return &module.header;
}
