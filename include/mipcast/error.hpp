#pragma once
#include <stdexcept>
#include <string>

#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_API_BEGIN

/// Every failure mipcast reports: a one-line message that names the file or parameter and the problem.
/// When a parameter is at fault, parameter() names it as the API spells it ("block", "threads", "zoom", ...)
/// and detail() is the message without it, so that a front end can name its own option instead.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
  Error(const std::string& parameter, const std::string& detail)
      : std::runtime_error(parameter + ": " + detail), parameter_(parameter), detail_(detail) {}
  const std::string& parameter() const { return parameter_; }
  const std::string& detail() const { return detail_; }

 private:
  std::string parameter_, detail_;
};

/// How an Error about a file's geometry that a given voxel spacing overrides ends; a front end replaces it by the
/// way its users give the spacing.
inline constexpr const char* kSpacingOverride = "the spacing parameter (SX, SY, SZ in mm) overrides it";

/// A volume or image larger than the memory limit, or memory the system refused.
class MemoryError : public Error {
 public:
  using Error::Error;
};

/// A render stopped through RenderControl::cancel.
class CancelledError : public Error {
 public:
  using Error::Error;
};

MIPCAST_API_END
}  // namespace mipcast
