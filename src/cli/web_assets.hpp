#pragma once
// The viewer page's files (web/), embedded at build time by cmake/embed_web.cmake.
#include <cstddef>
#include <span>

namespace mipcast::cli {

struct WebAsset {
  const char* path;  // URL path: "/" for index.html
  const char* type;  // Content-Type
  const char* data;
  size_t size;
};

std::span<const WebAsset> web_assets();

}  // namespace mipcast::cli
