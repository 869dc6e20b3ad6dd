// The fuzzers' inputs outside the fuzzers: every seed is a valid input, and every input a fuzzer once
// crashed on (fuzz/regressions/<target>/) now ends in a clean result or a mipcast::Error.
#include <gtest/gtest.h>

#include <fstream>

#include "fuzz/fuzz_input.hpp"
#include "fuzz/seeds.hpp"
#include "mipcast/error.hpp"
#include "mipcast/vrt.hpp"
#include "sample_files.hpp"
#include "src/cli/cli.hpp"
#include "src/cli/serve.hpp"
#include "src/io/readers.hpp"
#include "src/render/engine.hpp"
#include "test_util.hpp"

using namespace mipcast;
namespace fs = std::filesystem;

namespace {

std::vector<fs::path> files_in(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file()) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

TEST(FuzzInputs, EverySeedIsValid) {
  const auto dir = test::temp_dir("seeds");
  const int n = fuzz::write_seeds(dir / "corpus");
  EXPECT_GE(n, 20);
  for (fuzz::Kind k : fuzz::all_kinds()) {
    const auto seeds = files_in(dir / "corpus" / fuzz::kind_name(k));
    EXPECT_GE(seeds.size(), 1u) << fuzz::kind_name(k);
    for (const auto& s : seeds) {
      SCOPED_TRACE(s.string());
      const std::string bytes = test::slurp(s);
      const auto* data = reinterpret_cast<const uint8_t*>(bytes.data());
      if (k == fuzz::Kind::Request && !bytes.empty() && bytes[0] != '/') {  // a WebSocket message
        const std::string reply = cli::answer_message(bytes, true);
        EXPECT_NE(reply.find("\"status\": 200,"), std::string::npos) << reply.substr(0, reply.find('\n'));
        continue;
      }
      if (k == fuzz::Kind::Request) {
        std::string body;
        EXPECT_EQ(cli::answer_request(bytes, body), 200) << body;
        continue;
      }
      if (k == fuzz::Kind::Tf) {
        EXPECT_NO_THROW(parse_transfer_function(bytes, s.string()));
        fuzz::run_tf(data, bytes.size());
        continue;
      }
      if (k == fuzz::Kind::Cli) {
        const std::vector<std::string> args = fuzz::split_args(data, bytes.size());
        std::vector<const char*> argv;
        for (const auto& a : args) argv.push_back(a.c_str());
        cli::Invocation inv;
        ASSERT_EQ(cli::parse_command_line(int(argv.size()), argv.data(), inv), -1);
        EXPECT_NO_THROW(cli::check_options(inv));
        continue;
      }
      const fuzz::Case c = fuzz::unpack(k, data, bytes.size(), dir / "case");
      Loaded l;
      if (k == fuzz::Kind::Dicom) {  // a single slice: read whole, then refused as not a volume
        try {
          load_volume(c.inputs, c.options);
          ADD_FAILURE() << "a single 2D slice was accepted";
        } catch (const Error& e) {
          EXPECT_NE(std::string(e.what()).find("5x4x1 invalid"), std::string::npos) << e.what();
        }
        continue;
      }
      ASSERT_NO_THROW(l = load_volume(c.inputs, c.options));
      if (k == fuzz::Kind::DicomNative) {  // read by mipcast's own reader, not left to GDCM
        const std::string& in = c.inputs.front();
        EXPECT_TRUE(read_native_dicom_dir(in, check_dicom_dir(in), c.options).has_value());
      }
      EXPECT_GE(l.volume.dims[0] * l.volume.dims[1] * l.volume.dims[2], 3 * 4 * 5);
      // The full check the fuzzers run: reference and engine levels agree.
      fuzz::run_load(k, data, bytes.size(), dir / "case");
    }
  }
}

TEST(FuzzInputs, CrashRegressionsStayFixed) {
  const fs::path root = fs::path(MIPCAST_SOURCE_DIR) / "fuzz" / "regressions";
  const auto dir = test::temp_dir("regressions");
  int n = 0;
  for (fuzz::Kind k : fuzz::all_kinds()) {
    for (const auto& f : files_in(root / fuzz::kind_name(k))) {
      SCOPED_TRACE(f.string());
      const std::string bytes = test::slurp(f);
      const auto* data = reinterpret_cast<const uint8_t*>(bytes.data());
      if (k == fuzz::Kind::Cli)
        fuzz::run_cli(data, bytes.size());
      else if (k == fuzz::Kind::Request)
        fuzz::run_request(data, bytes.size());
      else if (k == fuzz::Kind::Tf)
        fuzz::run_tf(data, bytes.size());
      else
        fuzz::run_load(k, data, bytes.size(), dir / "case");
      ++n;
    }
  }
  std::cout << n << " regression inputs replayed\n";
}
