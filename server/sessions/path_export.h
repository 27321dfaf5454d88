// A session's recorded tool path as the spec's JSON
// (`[{"t_us","tip","rotation","rms_mm"}]`), as CSV (RFC 4180) or as a PLUS
// sequence metafile (.seq.mha) for 3D Slicer's Sequences and PerkTutor.
#pragma once

#include <Eigen/Core>
#include <span>
#include <string>
#include <string_view>

#include "server/sessions/session_store.h"

namespace station::server::sessions {

// The visible samples in time order (an invisible one has no tip). Extra
// fields beyond the spec: "cameras" (array) and "view".
std::string PathToJson(std::span<const Sample> samples);

// Header `session,trainee,task,t_us,visible,x_mm,y_mm,z_mm,qw,qx,qy,qz,rms_mm,cameras,view`
// and one CRLF-terminated row per sample, invisible ones included with empty
// pose fields. Text fields are quoted per RFC 4180 and defused against
// spreadsheet formula injection (see CsvField).
std::string PathToCsv(const SessionRecord& session, std::span<const Sample> samples);

// One CSV field: quoted when it holds a comma, quote, CR or LF (quotes
// doubled), and prefixed with an apostrophe when it starts with = + - @ TAB
// or CR, so a spreadsheet shows it as text instead of running it as a
// formula (OWASP "CSV Injection").
std::string CsvField(std::string_view text);

// What a PLUS sequence metafile needs beyond the samples.
struct SequenceExportOptions {
  std::string tool_name = "probe";  // frames "<Tool>ToTracker" (see igtl::FrameName)
  Eigen::Vector3d tip_in_tool = Eigen::Vector3d::Zero();  // tool frame, mm
};

// The path as a PLUS sequence metafile (PLUS "Sequence metafile" format, as
// PLUS's own tracker-only test files: a 1x1xN MET_UCHAR image of zeros whose
// frames carry the tracking data). Per frame: FrameNumber (0, 1, ...),
// Timestamp and UnfilteredTimestamp (capture time, seconds since the Unix
// epoch, microseconds exact), <Tool>ToTrackerTransform and
// <Tool>TipToTrackerTransform (16 numbers, row-major 4x4, tracker = world
// mm) with their ...TransformStatus (OK; INVALID and identity when the tool
// was not visible). Header extras: the session's registration
// (`session.registration_json`) as TrackerToCTTransform (CT LPS from world)
// and TrackerToRASTransform (CT RAS from world), RegistrationSource,
// RegistrationFreMm, and the session's id, trainee and task.
std::string PathToSequenceMetafile(const SessionRecord& session, std::span<const Sample> samples,
                                   const SequenceExportOptions& options);

}  // namespace station::server::sessions
