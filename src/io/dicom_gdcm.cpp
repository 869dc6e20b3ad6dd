// DICOM objects beyond native single-frame slices, through GDCM (part of the ITK module, src/io/itk_module.hpp):
// transfer syntax names, lossy pixel data, and the frames of enhanced multi-frame objects (their plane positions in
// per-frame functional groups).
#include <gdcmImageReader.h>
#include <gdcmReader.h>
#include <gdcmSequenceOfItems.h>
#include <gdcmUIDs.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <sstream>

#include "itk_module.hpp"
#include "mipcast/error.hpp"
#include "readers.hpp"

namespace mipcast {

namespace {

// The numbers of a decimal string (DS) element, or none when it is absent or not all numbers.
std::vector<double> numbers(const gdcm::DataSet& ds, const gdcm::Tag& t) {
  if (!ds.FindDataElement(t)) return {};
  const gdcm::ByteValue* bv = ds.GetDataElement(t).GetByteValue();
  if (!bv) return {};
  std::vector<double> v;
  std::istringstream in(std::string(bv->GetPointer(), bv->GetLength()));
  for (std::string item; std::getline(in, item, '\\');) {
    item.erase(std::find(item.begin(), item.end(), '\0'), item.end());
    char* end = nullptr;
    const double x = std::strtod(item.c_str(), &end);
    while (end && *end == ' ') ++end;
    if (end == item.c_str() || *end || !std::isfinite(x)) return {};
    v.push_back(x);
  }
  return v;
}

}  // namespace

std::string gdcm_syntax_label(const std::string& uid) {
  gdcm::UIDs u;
  std::string name = u.SetFromUID(uid.c_str()) && u.GetName() ? u.GetName() : "";
  name = name.substr(0, name.find(": "));  // "JPEG Baseline (Process 1): Default Transfer Syntax for ..."
  return uid + " (" + (name.empty() ? "unknown" : name) + ")";
}

bool lossy_pixel_data(const std::string& path, const std::string& syntax, const std::string& flag) {
  if (flag.rfind("01", 0) == 0) return true;
  if (syntax == "1.2.840.10008.1.2.4.50" || syntax == "1.2.840.10008.1.2.4.51") return true;
  if (syntax != "1.2.840.10008.1.2.4.81" && syntax != "1.2.840.10008.1.2.4.91") return false;
  // GDCM reads the code stream's header: JPEG-LS NEAR > 0, a JPEG 2000 irreversible wavelet.
  gdcm::ImageReader reader;
  reader.SetFileName(path.c_str());
  return reader.Read() && reader.GetImage().IsLossy();
}

std::optional<FramePlanes> read_frame_planes(const std::string& path, int64_t frames) {
  // The header up to the pixel data; GDCM reports a failure for some deflated files whose stream ends soon after
  // the pixel data's header, which a whole read does not.
  auto reader = std::make_unique<gdcm::Reader>();
  reader->SetFileName(path.c_str());
  const gdcm::Tag pixels(0x7fe0, 0x0010);
  if (!reader->ReadUpToTag(pixels, {pixels})) {
    reader = std::make_unique<gdcm::Reader>();
    reader->SetFileName(path.c_str());
    if (!reader->Read()) throw Error(path + ": cannot read the DICOM header");
  }
  const gdcm::DataSet& ds = reader->GetFile().GetDataSet();
  const gdcm::Tag shared_tag(0x5200, 0x9229), per_frame_tag(0x5200, 0x9230);
  if (!ds.FindDataElement(per_frame_tag)) return std::nullopt;  // no per-frame groups: ITK's geometry

  // Sequences parsed from bytes live as long as their smart pointers: keep them all.
  std::vector<gdcm::SmartPointer<gdcm::SequenceOfItems>> keep;
  const auto items = [&](const gdcm::DataSet& d, const gdcm::Tag& t) -> gdcm::SequenceOfItems* {
    if (!d.FindDataElement(t)) return nullptr;
    keep.push_back(d.GetDataElement(t).GetValueAsSQ());
    gdcm::SequenceOfItems* sq = keep.back();
    return sq && sq->GetNumberOfItems() > 0 ? sq : nullptr;
  };
  const gdcm::SequenceOfItems* per_frame = items(ds, per_frame_tag);
  if (!per_frame || int64_t(per_frame->GetNumberOfItems()) != frames)
    throw Error(path + ": malformed DICOM: " + std::to_string(per_frame ? per_frame->GetNumberOfItems() : 0) +
                " per-frame functional groups for " + std::to_string(frames) + " frames");
  const gdcm::SequenceOfItems* shared_sq = items(ds, shared_tag);
  const gdcm::DataSet* shared = shared_sq ? &shared_sq->GetItem(1).GetNestedDataSet() : nullptr;
  // A functional group macro (its sequence's item) of a frame: in the frame's groups, else in the shared ones.
  const auto macro = [&](const gdcm::DataSet& frame, uint16_t g, uint16_t e) -> const gdcm::DataSet* {
    for (const gdcm::DataSet* d : {&frame, shared})
      if (d)
        if (const gdcm::SequenceOfItems* sq = items(*d, gdcm::Tag(g, e))) return &sq->GetItem(1).GetNestedDataSet();
    return nullptr;
  };
  const auto value = [&](const gdcm::DataSet& frame, uint16_t g, uint16_t e, uint16_t vg, uint16_t ve) {
    const gdcm::DataSet* m = macro(frame, g, e);
    return m ? numbers(*m, gdcm::Tag(vg, ve)) : std::vector<double>{};
  };

  FramePlanes p;
  std::vector<double> orientation0, spacing0, rescale0;
  for (int64_t f = 0; f < frames; ++f) {
    const gdcm::DataSet& frame = per_frame->GetItem(size_t(f) + 1).GetNestedDataSet();
    const std::string which = path + ": frame " + std::to_string(f + 1);
    const std::vector<double> pos = value(frame, 0x0020, 0x9113, 0x0020, 0x0032);  // Plane Position, IPP
    const std::vector<double> ori = value(frame, 0x0020, 0x9116, 0x0020, 0x0037);  // Plane Orientation, IOP
    const std::vector<double> sp = value(frame, 0x0028, 0x9110, 0x0028, 0x0030);   // Pixel Measures, Pixel Spacing
    std::vector<double> rescale = value(frame, 0x0028, 0x9145, 0x0028, 0x1052);    // Pixel Value Transformation
    for (double v : value(frame, 0x0028, 0x9145, 0x0028, 0x1053)) rescale.push_back(v);
    if (pos.size() != 3) throw Error(which + " has no image position (Plane Position Sequence)");
    if (ori.size() != 6) throw Error(which + " has no image orientation (Plane Orientation Sequence)");
    if (f == 0) {
      orientation0 = ori, spacing0 = sp, rescale0 = rescale;
    } else {
      for (size_t i = 0; i < 6; ++i)
        if (std::abs(ori[i] - orientation0[i]) > 1e-4)
          throw Error(which +
                      " has another orientation than frame 1: frames of several orientations are not supported");
      if (sp != spacing0) throw Error(which + " has another pixel spacing than frame 1: not supported");
      if (rescale != rescale0)
        throw Error(which + " has another rescale slope or intercept than frame 1: not supported");
    }
    p.positions.push_back({pos[0], pos[1], pos[2]});
  }
  if (spacing0.size() == 2 && spacing0[0] > 0 && spacing0[1] > 0) p.pixel_spacing = spacing0;
  for (int a = 0; a < 3; ++a) p.row[a] = orientation0[a], p.col[a] = orientation0[3 + a];
  for (auto* v : {&p.row, &p.col}) {
    const double len = std::sqrt((*v)[0] * (*v)[0] + (*v)[1] * (*v)[1] + (*v)[2] * (*v)[2]);
    if (!(len > 1e-6)) throw Error(path + ": image orientation (Plane Orientation Sequence) is not two directions");
    for (double& x : *v) x /= len;
  }
  return p;
}

}  // namespace mipcast
