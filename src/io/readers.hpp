#pragma once
// Internal: the individual readers behind load_volume.
#include <array>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mipcast/atomic_file.hpp"
#include "mipcast/export.hpp"
#include "mipcast/io.hpp"

struct z_stream_s;

namespace mipcast {
MIPCAST_INTERNAL_BEGIN

/// The file slices (file axis 2) a reader reads: all of them, or those of the part that opt.part chooses.
struct SliceRange {
  int64_t first = 0;              // file slices first .. first + dims[2] - 1
  std::array<int64_t, 3> dims{};  // file dims of the slices read
  PartPlace place;                // where they sit in the whole volume
};
/// Checks the whole file's `dims` (and the memory of the slices read, at `bytes` a voxel), asks opt.part for its
/// planes given the file's orientation in `info`, and checks them (Error "part: ..."). Errors name `name`.
SliceRange choose_slices(const std::string& name, const std::array<int64_t, 3>& dims, size_t bytes,
                         const LoadInfo& info, const LoadOptions& opt);
Loaded read_raw(const std::vector<std::string>& inputs, const LoadOptions& opt);
/// Voxels a reader leaves to mipcast's own code: file slices first .. first + dims[2] - 1 of a volume stored
/// slice after slice from byte `offset` of `file`, in raw type `type` (u8, i16le, f32be, ...).
struct VoxelPlan {
  std::string file;
  uint64_t offset = 0;
  std::string type;
  int64_t first = 0;
  std::array<int64_t, 3> dims{};    // file dims of the slices to read
  std::array<double, 3> spacing{};  // mm, along the file axes
  // "gzip", "zlib": the voxels are compressed, their stream starting at byte `stream_start` of `file`, and `offset`
  // is in the decompressed stream. "": stored as they are.
  std::string compression;
  uint64_t stream_start = 0;
};
/// The decompressed bytes of a zlib or gzip stream (gzip: all its members, each with its length and CRC checked)
/// starting at byte `start` of `file`; `kind` ("gzip", "zlib") names it in errors. Corrupt data, and a stream that
/// ends before its end marker, are Errors naming the file.
class Inflater {
 public:
  Inflater(const std::string& file, uint64_t start, const std::string& kind);
  ~Inflater();
  Inflater(const Inflater&) = delete;
  Inflater& operator=(const Inflater&) = delete;
  /// Up to n bytes into p, at least 1 unless the stream has ended: then 0.
  size_t some(unsigned char* p, size_t n);
  /// n bytes into p (nullptr: skipped); fewer only where the stream ends. Returns how many.
  uint64_t read(char* p, uint64_t n);
  /// Back to the stream's start.
  void rewind();

 private:
  std::string file_, kind_;
  uint64_t start_, at_ = 0, total_ = 0;
  int fd_ = -1;
  bool ended_ = false;
  std::unique_ptr<z_stream_s> z_;
  std::vector<unsigned char> in_;
};
/// NIfTI, NRRD or MetaImage through ITK's image IO; `format` names the expected format. With `plan`, the voxels of
/// an uncompressed file whose values ITK gives as stored are not read: `plan` says where they are, and the
/// Loaded has the description without the volume (read_voxel_plan reads it).
Loaded read_itk_file(const std::string& path, const std::string& format, const LoadOptions& opt,
                     VoxelPlan* plan = nullptr);
/// The bytes the zlib or gzip stream of `file` from byte `start` decompresses to, read to its end (gzip: every member,
/// each with its length and CRC checked); `kind` ("gzip", "zlib") names it in errors. A stream that is corrupt or ends
/// before its end marker is an Error naming the file.
uint64_t inflated_size(const std::string& file, uint64_t start, const std::string& kind);
/// The header of an NRRD or MetaImage file as lines, each also as a trimmed ("key", "value") pair (("", "") for a
/// line without one, and an NRRD comment); `end` is the byte after the header (NRRD: after its blank line, or the end
/// of a detached header; MetaImage: after the ElementDataFile line), `complete` whether that end was found.
struct HeaderFields {
  std::vector<std::string> lines;
  std::vector<std::pair<std::string, std::string>> fields;
  uint64_t end = 0;
  bool complete = false;
};
HeaderFields read_header(const std::string& path, bool nrrd);
/// Whether `path` is a file whose voxels are compressed (.nii.gz, gzip NRRD, zlib MetaImage), or, of the formats
/// that can be, uncompressed (.nii, raw NRRD, uncompressed MetaImage): a look at the header only.
bool compressed_voxels(const std::string& path);
bool uncompressed_voxels(const std::string& path);
/// For a file of compressed voxels: an uncompressed twin in `dir` (.nii; a detached .nhdr or .mhd header beside a
/// .raw of the voxels), its stream decompressed once, checked to its end. None for other files and for the headers a
/// twin would change the meaning of (line skips, lists of files). Its files go with it, and with the signals that
/// install_output_cleanup() handles.
struct Twin {
  std::unique_ptr<ScratchFile> header, data;  // header: none for NIfTI
  const std::string& path() const { return header ? header->path() : data->path(); }
};
std::unique_ptr<Twin> decompressed_twin(const std::string& path, const std::string& dir);
/// An Error naming `file` unless its stream decompresses to `declared` bytes.
void check_inflated_size(const std::string& file, uint64_t start, const std::string& kind, uint64_t declared);
/// Reads the voxels of `plan` into `l` (whose info the reader filled), on all cores, with large reads.
void read_voxel_plan(const VoxelPlan& plan, Loaded& l, const LoadOptions& opt);
std::vector<std::string> natural_sorted_files(const std::string& dir);
/// What check_dicom_file saw of a DICOM file.
struct DicomHeader {
  bool dicom = false;      // false: not a DICOM file (left to the parser)
  std::string syntax;      // transfer syntax UID ("" when the file meta information has none)
  std::string series_uid;  // Series Instance UID ("" when absent, or inside a deflated data set)
  // The top-level image elements the native reader needs (src/io/dicom_native.cpp), as stored, with trailing spaces
  // and NULs removed; empty when absent. Not filled for deflated data sets or syntaxes mipcast does not read.
  bool preamble = false;  // a Part 10 file (else a bare data set)
  std::string sop_class, photometric, frames, position, orientation, pixel_spacing, intercept, slope, lossy;
  uint64_t rows = 0, cols = 0, bits_allocated = 0, bits_stored = 0, high_bit = 0, pixel_representation = 0;
  uint64_t samples = 0;               // 0: absent
  bool other_image_elements = false;  // overlays (60xx), a modality or VOI LUT sequence, pixel padding range...
  uint64_t pixel_offset = 0, pixel_bytes = 0;  // native Pixel Data: where its value starts, its length
  bool pixel_data = false;                     // a top-level Pixel Data element (native or encapsulated)
};
/// Checks every data element length of a DICOM Part 10 file against its size (other files are left alone);
/// throws Error naming the file, the element and the byte offset.
DicomHeader check_dicom_file(const std::string& path);
/// check_dicom_file of every regular file of `dir`, on all cores: the DICOM files, as (path, header) in directory
/// order. Throws the Error of the first file in that order that fails, as a loop over them would.
using DicomFiles = std::vector<std::pair<std::string, DicomHeader>>;
DicomFiles check_dicom_dir(const std::string& dir);
/// A DICOM series through GDCM (in the reader child), from the headers of check_dicom_dir(dir).
Loaded read_dicom_dir(const std::string& dir, const DicomFiles& headers, const LoadOptions& opt);
/// A DICOM series of native CT or MR slices read by mipcast's own code (src/io/dicom_native.cpp), on all cores, with
/// the volume, geometry, warnings and errors read_dicom_dir gives; none when the directory holds other DICOM files
/// (read_dicom_dir reads those).
std::optional<Loaded> read_native_dicom_dir(const std::string& dir, const DicomFiles& headers, const LoadOptions& opt);

// src/io/dicom.cpp: transfer syntaxes, lossy pixel data and the frames of enhanced multi-frame objects.

/// Whether mipcast reads pixel data in transfer syntax `uid` ("": none given, GDCM's guess, read).
bool transfer_syntax_supported(const std::string& uid);
/// "UID (name)", the name as GDCM's dictionary has it ("unknown" when it has none).
std::string syntax_label(const std::string& uid);
/// Error "<path>: transfer syntax UID (name) is not supported ...".
[[noreturn]] void refuse_transfer_syntax(const std::string& path, const std::string& uid);
/// Whether a file's pixel data are or were lossy compressed: its Lossy Image Compression (0028,2110) `flag` is "01",
/// its syntax is lossy by definition (JPEG baseline and extended), or, in the syntaxes that hold lossy or lossless
/// streams (JPEG-LS near-lossless, JPEG 2000), GDCM finds the code stream lossy.
bool lossy_pixel_data(const std::string& path, const std::string& syntax, const std::string& flag);
/// "" when an Image Position (Patient) `value` holds 3 finite numbers; else what is wrong with it (GDCM reads a
/// number it cannot parse as 0, which moves the slice without a word).
std::string bad_position(const std::string& value);
/// The Pixel Spacing and Image Orientation (Patient) of DICOM file `file`, from its header `h`: an Error naming the
/// file and the element when one is no geometry, unless the spacing is given (opt.spacing); then a degenerate
/// orientation is a warning in `info`.
void check_dicom_geometry(const std::string& file, const DicomHeader& h, const LoadOptions& opt, LoadInfo& info);
/// The warning for `lossy` of `total` files with lossy pixel data, the first of them in `syntax`.
std::string lossy_warning(size_t lossy, size_t total, const std::string& syntax);

/// The order of a stack of slices, or of the frames of one file (`frames`), and its spacing, from their positions along
/// the normal of rows and columns of direction `row` and `col`. Uneven gaps and a gantry tilt add warnings to `info`,
/// and so do duplicate positions of slices; duplicate positions of frames are an Error. Errors name `name` and the
/// stack, `what` ("slices of series UID", "frames").
struct StackOrder {
  std::vector<size_t> order;  // indices from the lowest position along the normal up
  double spacing = 0;         // the mean gap, mm
  std::array<double, 3> normal{};
};
StackOrder order_stack(const std::string& name, const std::string& what, bool frames,
                       const std::vector<std::array<double, 3>>& positions, const std::array<double, 3>& row,
                       const std::array<double, 3>& col, LoadInfo& info);
/// The plane of each frame of a multi-frame DICOM file of `frames` frames from its functional groups (enhanced CT,
/// MR and the like), and their orientation and pixel spacing: none when it has no per-frame functional groups.
/// Frames that differ in orientation, pixel spacing or rescale are an Error naming the file.
struct FramePlanes {
  std::array<double, 3> row{}, col{};
  std::vector<double> pixel_spacing;  // Pixel Spacing: between rows, between columns; none when absent
  std::vector<std::array<double, 3>> positions;
};
std::optional<FramePlanes> read_frame_planes(const std::string& path, int64_t frames);
/// Checks the MetaImage header fields ITK's MetaIO mishandles (NDims or DimSize not positive, an empty
/// ElementDataFile, a CompressedDataSize beyond the file); throws Error naming the file.
void check_metaimage_header(const std::string& path);

MIPCAST_INTERNAL_END
}  // namespace mipcast
