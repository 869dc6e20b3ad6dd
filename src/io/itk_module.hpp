#pragma once
// Internal: the ITK module (src/io/module.hpp): the readers built on ITK's image IO and GDCM (itk_readers.cpp,
// dicom_gdcm.cpp), loaded by the first file that needs them. readers.hpp's read_itk_file, read_dicom_dir and
// syntax_label call into it (itk_module.cpp).
#include <string>

#include "mipcast/export.hpp"
#include "module.hpp"
#include "readers.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

struct ItkModule {
  ModuleHeader header;
  Loaded (*read_file)(const std::string& path, const std::string& format, const LoadOptions& opt, VoxelPlan* plan);
  Loaded (*read_dicom_dir)(const std::string& dir, const DicomFiles& headers, const LoadOptions& opt);
  std::string (*syntax_label)(const std::string& uid);
};

/// The ITK module, loaded on first use; errors name `what` (the file that needs it). A reader child needs it loaded
/// before the fork (load.cpp).
const ItkModule& itk_module(const std::string& what);

// The module's own functions behind the entries above.
Loaded itk_read_file(const std::string& path, const std::string& format, const LoadOptions& opt, VoxelPlan* plan);
Loaded gdcm_read_dicom_dir(const std::string& dir, const DicomFiles& headers, const LoadOptions& opt);
std::string gdcm_syntax_label(const std::string& uid);

MIPCAST_INTERNAL_END
}  // namespace mipcast
