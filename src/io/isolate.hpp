#pragma once
// Internal: runs a reader in a child process, so that a parser library that aborts, crashes or runs out of
// memory on a hostile file (GDCM asserts on malformed DICOM, MetaIO reads past a malformed header) costs one
// error message, not the process.
#include <functional>
#include <string>

#include "mipcast/export.hpp"
#include "mipcast/io.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Runs `read` in a forked child and returns its result, sent back through a pipe. An Error thrown by `read`
/// is rethrown here; a child that dies becomes Error("<path>: <what> parser failed ..."). With isolation
/// switched off (opt.isolate false, as the fuzzers do to see coverage) `read` runs in-process.
Loaded run_isolated(const std::string& path, const std::string& what, const LoadOptions& opt,
                    const std::function<Loaded()>& read);
/// The same for a reader that may leave the voxels to mipcast's own code (a VoxelPlan, src/io/readers.hpp): they are
/// then read here, in the parent, with no copy through the child.
struct VoxelPlan;
/// Where a reader reports the fraction of slices read (slices_to_volume): opt.progress, or in a reader child what
/// takes the report to the parent, which calls opt.progress with it.
const std::function<void(double)>& reader_progress(const LoadOptions& opt);
Loaded run_isolated(const std::string& path, const std::string& what, const LoadOptions& opt,
                    const std::function<Loaded(VoxelPlan&)>& read);

MIPCAST_INTERNAL_END
}  // namespace mipcast
