// A session's recorded tool path as the spec's JSON
// (`[{"t_us","tip","rotation","rms_mm"}]`) or as CSV (RFC 4180).
#pragma once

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

}  // namespace station::server::sessions
