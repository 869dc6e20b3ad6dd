#pragma once
// The mipcast command line: parsing into an Invocation, and running it.
#include <string>

#include "commands.hpp"

namespace mipcast::cli {

/// Parses argv into `inv`. Returns -1 when a command is to run, otherwise the exit code to return at once
/// (0 after --help or --version, 2 after a parse error, reported on stderr in one line).
int parse_command_line(int argc, const char* const* argv, Invocation& inv);

/// parse_command_line, then run_command with every error turned into one "mipcast: error:" line.
int run_cli(int argc, const char* const* argv);

}  // namespace mipcast::cli
