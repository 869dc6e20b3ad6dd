#pragma once
// Running the mipcast command from tests.
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace mipcast::test {

struct RunResult {
  int status;
  std::string out, err;
};

inline RunResult run(const std::string& args, const std::filesystem::path& dir, const std::string& shell_prefix = "") {
  const std::string out = (dir / "stdout.txt").string(), err = (dir / "stderr.txt").string();
  const std::string cmd =
      shell_prefix + std::string(MIPCAST_EXE) + " " + args + " >" + out + " 2>" + err + " </dev/null";
  const int rc = std::system(cmd.c_str());
  auto slurp = [](const std::string& p) {
    std::ifstream in(p);
    return std::string((std::istreambuf_iterator<char>(in)), {});
  };
  return {WIFEXITED(rc) ? WEXITSTATUS(rc) : 128, slurp(out), slurp(err)};
}

// Counts stderr lines that are not progress or load messages.
inline int error_lines(const std::string& err) {
  std::istringstream in(err);
  std::string line;
  int n = 0;
  while (std::getline(in, line))
    if (line.rfind("mipcast: error:", 0) == 0) ++n;
  return n;
}

}  // namespace mipcast::test
