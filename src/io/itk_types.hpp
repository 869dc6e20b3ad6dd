#pragma once
// Internal: ITK's voxel component types as C++ types, for the readers that read through ITK or stand in for it.
#include <itkImageIOBase.h>

#include <cstdint>
#include <string>

#include "mipcast/error.hpp"
#include "mipcast/export.hpp"

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// Calls f(T{}) with the C++ type of an ITK component type.
template <class F>
void with_component_type(itk::IOComponentEnum c, const std::string& path, F&& f) {
  switch (c) {
    case itk::IOComponentEnum::UCHAR:
      return f(uint8_t{});
    case itk::IOComponentEnum::CHAR:
      return f(int8_t{});
    case itk::IOComponentEnum::USHORT:
      return f(uint16_t{});
    case itk::IOComponentEnum::SHORT:
      return f(int16_t{});
    case itk::IOComponentEnum::UINT:
      return f(uint32_t{});
    case itk::IOComponentEnum::INT:
      return f(int32_t{});
    case itk::IOComponentEnum::ULONG:
    case itk::IOComponentEnum::ULONGLONG:
      return f(uint64_t{});
    case itk::IOComponentEnum::LONG:
    case itk::IOComponentEnum::LONGLONG:
      return f(int64_t{});
    case itk::IOComponentEnum::FLOAT:
      return f(float{});
    case itk::IOComponentEnum::DOUBLE:
      return f(double{});
    default:
      throw Error(path + ": unsupported voxel type");
  }
}

/// The type GDCM rescales DICOM pixel data into (its best fit for the rescaled values) for one grey sample of
/// `bits_allocated` (8 or 16) and `bits_stored` bits, signed or not, and Rescale Intercept and Slope; none
/// (UNKNOWNCOMPONENTTYPE) where mipcast leaves the series to GDCM (src/io/dicom_native.cpp).
itk::IOComponentEnum rescaled_component(uint64_t bits_allocated, uint64_t bits_stored, bool is_signed, double intercept,
                                        double slope);
/// `count` stored values (bits above Bits Stored already cleared or sign-extended) rescaled as GDCM rescales them
/// into T: T(slope * value + intercept).
template <class T>
void rescale_stored(const char* stored, uint64_t bits_allocated, bool is_signed, size_t count, double intercept,
                    double slope, T* out);

MIPCAST_INTERNAL_END
}  // namespace mipcast
