// DICOM CT series reading and writing with GDCM.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <string>
#include <vector>

#include "core/result.h"
#include "ct/volume.h"

namespace station::ct {

// One CT image file: the header fields the series assembly needs, and its
// pixels in HU (RescaleSlope/Intercept of this file applied) when read.
struct DicomSlice {
  std::filesystem::path file;
  std::string modality;
  std::string series_uid;  // may be empty (anonymised files)
  int rows = 0;
  int cols = 0;
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();  // ImagePositionPatient, LPS
  Eigen::Vector3d row_dir = Eigen::Vector3d::UnitX();     // IOP[0..2]: along a row (+i)
  Eigen::Vector3d col_dir = Eigen::Vector3d::UnitY();     // IOP[3..5]: down a column (+j)
  double spacing_i_mm = 1.0;                              // PixelSpacing[1]: between columns
  double spacing_j_mm = 1.0;                              // PixelSpacing[0]: between rows
  double slope = 1.0;
  double intercept = 0.0;
  double slice_thickness_mm = 0.0;  // informative only; spacing comes from positions
  double gantry_tilt_deg = 0.0;
  int instance_number = 0;
  std::vector<float> hu;  // rows * cols, row-major (i fastest), when pixels were read
};

// Reads one file's header (and pixels when `read_pixels`). Fails with the file
// name and the reason for files GDCM cannot parse, truncated pixel data,
// compressed data it cannot decode, multi-frame or colour images, and missing
// geometry (ImagePositionPatient, ImageOrientationPatient, PixelSpacing).
core::Result<DicomSlice> ReadDicomSlice(const std::filesystem::path& file, bool read_pixels);

// Assembles the CT series in `folder` (files without the DICM signature that
// GDCM cannot read either are skipped as non-DICOM; hidden files and DICOMDIR
// too). Slices are sorted by ImagePositionPatient along the slice normal
// (never InstanceNumber) and the slice spacing comes from the positions.
// Errors: no CT files, non-CT modality, more than one series or mixed
// orientation/size/pixel spacing, duplicate positions, missing slices
// (a gap over 1.5x the median step) or irregular spacing. Gantry tilt (slice
// positions not stepping along the normal) is resampled onto an orthogonal
// grid with bilinear interpolation in each slice plane.
core::Result<Volume> LoadDicomSeries(const std::filesystem::path& folder);

// Writes one slice as a CT Image Storage file (explicit VR little endian,
// int16 pixels stored as round((hu - intercept) / slope)). Fields that are
// empty get fresh UIDs. Used by the phantom generator and the loader tests.
struct DicomWriteInfo {
  std::string modality = "CT";
  std::string series_uid;
  std::string study_uid;
  std::string series_description = "station phantom";
  std::string patient_name = "Phantom^Hip";
};
core::Status WriteDicomSlice(const DicomSlice& slice, const DicomWriteInfo& info,
                             const std::filesystem::path& file);

// Writes `volume` (which must have orthonormal direction columns) as a CT
// series, one file per k slice named slice_0000.dcm ..., into `folder`
// (created if missing).
core::Status WriteDicomSeries(const Volume& volume, const std::filesystem::path& folder,
                              const DicomWriteInfo& info);

}  // namespace station::ct
