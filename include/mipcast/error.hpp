#pragma once
#include <stdexcept>
#include <string>

namespace mipcast {

/// Every failure mipcast reports to a user: a one-line message that names the file (or option) and the problem.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace mipcast
