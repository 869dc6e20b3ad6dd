#include "itk_module.hpp"

namespace mipcast {

const ItkModule& itk_module(const std::string& what) {
  return reinterpret_cast<const ItkModule&>(module_entry("itk", what));
}

Loaded read_itk_file(const std::string& path, const std::string& format, const LoadOptions& opt, VoxelPlan* plan) {
  return itk_module(path).read_file(path, format, opt, plan);
}

Loaded read_dicom_dir(const std::string& dir, const DicomFiles& headers, const LoadOptions& opt) {
  return itk_module(dir).read_dicom_dir(dir, headers, opt);
}

std::string syntax_label(const std::string& uid) { return itk_module("transfer syntax " + uid).syntax_label(uid); }

}  // namespace mipcast
