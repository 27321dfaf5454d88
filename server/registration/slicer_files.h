// 3D Slicer's file formats for the CT's points and the registration: markups
// (.mrk.json, and the older .fcsv) in and out, and the solved registration as
// an ITK transform file (.tfm) that Slicer loads as a transform node. Pure:
// text in, text out.
//
// Frames: the station keeps CT points in DICOM patient LPS mm; Slicer shows
// RAS (x and y negated). Markups files name their system
// ("coordinateSystem": "LPS"|"RAS"; .fcsv "# CoordinateSystem = LPS|RAS|0|1",
// 0 = RAS, 1 = LPS, RAS when absent); we read either and write LPS.
#pragma once

#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::server::registration {

// One control point, in CT LPS mm.
struct MarkupPoint {
  std::string label;
  Eigen::Vector3d lps = Eigen::Vector3d::Zero();
};

// Reads every control point of every markup in a .mrk.json; `source` names
// the file in errors. Error: not JSON, no control points, a position that is
// not three finite numbers, an unknown coordinate system.
core::Result<std::vector<MarkupPoint>> ParseMarkupsJson(std::string_view text,
                                                        const std::string& source);
// Reads a .fcsv (columns from its "# columns =" line, else Slicer's
// id,x,y,z,...,label order).
core::Result<std::vector<MarkupPoint>> ParseFcsv(std::string_view text, const std::string& source);
// By the file name: .mrk.json or .fcsv (case-insensitive); anything else is
// an error.
core::Result<std::vector<MarkupPoint>> ParseMarkupsFile(std::string_view text,
                                                        const std::string& file_name);
// True for names ending in .mrk.json or .fcsv.
bool IsMarkupsFileName(const std::string& file_name);

// A point list markup (Slicer's "Fiducial" type) named `name`, in LPS.
std::string EncodeMarkupsJson(const std::vector<MarkupPoint>& points, const std::string& name);
std::string EncodeFcsv(const std::vector<MarkupPoint>& points);

// Fiducial ids from labels: the label's trailing digits ("F-3" -> 3), else
// the point's position in the list (1-based). Error: two points with one id.
core::Result<std::vector<int>> FiducialIds(const std::vector<MarkupPoint>& points,
                                           const std::string& source);

// The registration (CT LPS from world) as an ITK text transform
// (AffineTransform_double_3_3). ITK files hold the resampling transform in
// LPS (parent to child); Slicer loads the file as a transform node whose
// to-parent matrix is RAS_from_LPS * ct_from_world, i.e. TrackerToRAS: it
// maps the tracker frame Slicer receives over OpenIGTLink onto the CT as
// Slicer shows it. So the file holds RAS_from_LPS * world_from_ct.
std::string EncodeItkTfm(const core::RigidTransform& ct_from_world);
// The inverse of EncodeItkTfm: ct_from_world from a .tfm holding one
// AffineTransform_(double|float)_3_3 with a zero centre; error for anything
// else or a matrix that is not a rotation.
core::Result<core::RigidTransform> ParseItkTfm(std::string_view text, const std::string& source);

}  // namespace station::server::registration
