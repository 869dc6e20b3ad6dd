// One libFuzzer target per input path; MIPCAST_FUZZ_KIND (a fuzz::Kind) picks it at compile time.
#include <unistd.h>

#include <cstdint>
#include <filesystem>

#include "fuzz/fuzz_input.hpp"
#include "mipcast/io.hpp"
#include "mipcast/volume.hpp"

namespace {
std::filesystem::path work_dir;
}

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  // Small volumes only (a declared size above 2 MiB must be refused before allocation), so that each input,
  // rendered with the reference and three engine levels, takes milliseconds.
  mipcast::fuzz::settings().memory_limit = size_t(2) << 20;
  // DICOM parsing in-process, so that the fuzzer sees its coverage (crashes are isolated in production).
  if (!std::getenv("MIPCAST_FUZZ_ISOLATE")) mipcast::fuzz::settings().isolate = false;
  const char* tmp = std::getenv("MIPCAST_FUZZ_TMP");
  work_dir =
      std::filesystem::path(tmp ? tmp : "/tmp") /
      ("mipcast-fuzz-" + std::string(mipcast::fuzz::kind_name(MIPCAST_FUZZ_KIND)) + "-" + std::to_string(::getpid()));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using mipcast::fuzz::Kind;
  if (MIPCAST_FUZZ_KIND == Kind::Cli)
    mipcast::fuzz::run_cli(data, size);
  else if (MIPCAST_FUZZ_KIND == Kind::Request)
    mipcast::fuzz::run_request(data, size);
  else if (MIPCAST_FUZZ_KIND == Kind::Tf)
    mipcast::fuzz::run_tf(data, size);
  else
    mipcast::fuzz::run_load(MIPCAST_FUZZ_KIND, data, size, work_dir);
  return 0;
}
