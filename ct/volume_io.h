// Loading and saving CT volumes: DICOM series, NIfTI, NRRD, MetaImage and
// InVesalius projects, all converted to HU in DICOM patient LPS coordinates.
#pragma once

#include <filesystem>

#include "core/result.h"
#include "ct/volume.h"

namespace station::ct {

// Loads a volume from `path`, choosing the reader by what it is: a folder is a
// DICOM series (see LoadDicomSeries), otherwise by extension (.nii, .nii.gz,
// .nrrd, .nhdr, .mha, .mhd, .inv3; a single .dcm file is read as a one-file
// series folder is not: pass its folder). Every failure names the file and
// what is wrong with it.
core::Result<Volume> LoadVolume(const std::filesystem::path& path);

// NIfTI-1/2 (.nii, .nii.gz) through niftilib. The sform (else qform, else the
// pixel dimensions) gives RAS mm, converted to LPS by negating x and y.
// scl_slope/scl_inter are applied when set (slope != 0 and finite).
core::Result<Volume> LoadNifti(const std::filesystem::path& path);

// NRRD (.nrrd, .nhdr) through teem. Space directions in RAS or LPS are
// converted to LPS; without a space, the axis spacings are used as LPS axes.
core::Result<Volume> LoadNrrd(const std::filesystem::path& path);

// MetaImage (.mha with the data inline, .mhd with ElementDataFile), raw or
// zlib compressed (CompressedData = True). Coordinates are LPS (ITK's rule).
core::Result<Volume> LoadMetaImage(const std::filesystem::path& path);

// InVesalius 3 project (.inv3): a gzipped tar holding main.plist (matrix
// shape, dtype, spacing) and matrix.dat (raw int16 HU, z-major). InVesalius
// keeps no patient position: the origin is put at the grid centre.
core::Result<Volume> LoadInv3(const std::filesystem::path& path);

// Writes `volume` as an uncompressed MetaImage (.mha, MET_SHORT, HU rounded
// and clamped to int16), via a temporary file renamed into place.
core::Status WriteMetaImage(const Volume& volume, const std::filesystem::path& path);

// Writes `bytes` to `path` through a temporary file in the same folder that is
// renamed into place, so readers never see a partial file.
core::Status WriteFileAtomically(const std::filesystem::path& path, std::string_view bytes);

}  // namespace station::ct
