#pragma once
// Internal: the parts of mipcast_io that need large third-party libraries (movies: FFmpeg, giflib, libwebp) live in
// modules loaded on first use, so that a command, a program or the Python module that does not use them does not
// load those libraries at its start.
#include <string>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// What every module's entry point starts with.
struct ModuleHeader {
  const char* version;  // the mipcast version the module was built for (MIPCAST_VERSION)
};

/// The entry of module `name`: the library libmipcast_NAME.so in the directory of libmipcast_io, loaded once and
/// kept, whose function `mipcast_module_NAME` returns it. Throws Error("<what>: ...") naming the module's file when
/// it is missing, fails to load or was built for another version.
const ModuleHeader& module_entry(const std::string& name, const std::string& what);

MIPCAST_INTERNAL_END
}  // namespace mipcast
