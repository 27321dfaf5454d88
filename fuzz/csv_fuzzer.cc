// Fuzzes the CSV export of a session path (names and views come from
// instructors and browsers): the output must read back, per RFC 4180, as
// the header plus one row of 15 fields per sample, each text field equal to
// what was written (after the apostrophe that defuses a formula), and no
// text field may start like a spreadsheet formula.
#include <fuzzer/FuzzedDataProvider.h>

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "fuzz/fuzz_check.h"
#include "server/sessions/path_export.h"

namespace {

using station::server::sessions::Sample;
using station::server::sessions::SessionRecord;
using Row = std::vector<std::string>;

// A strict RFC 4180 reader (CRLF rows, quoted fields with doubled quotes);
// fails the run on anything malformed.
std::vector<Row> ReadCsv(const std::string& csv) {
  std::vector<Row> rows(1);
  std::string field;
  size_t i = 0;
  while (i < csv.size()) {
    if (csv[i] == '"' && field.empty()) {
      for (++i;; ++i) {
        FUZZ_CHECK(i < csv.size(), "unterminated quoted field");
        if (csv[i] == '"' && (i + 1 >= csv.size() || csv[i + 1] != '"')) break;
        if (csv[i] == '"') ++i;
        field.push_back(csv[i]);
      }
      ++i;
      FUZZ_CHECK(i < csv.size() && (csv[i] == ',' || csv[i] == '\r'), "text after a quote");
      continue;
    }
    if (csv[i] == ',') {
      rows.back().push_back(std::move(field));
      field.clear();
      ++i;
    } else if (csv[i] == '\r') {
      FUZZ_CHECK(i + 1 < csv.size() && csv[i + 1] == '\n', "CR without LF");
      rows.back().push_back(std::move(field));
      field.clear();
      rows.emplace_back();
      i += 2;
    } else {
      FUZZ_CHECK(csv[i] != '"' && csv[i] != '\n', "bare quote or LF in a field");
      field.push_back(csv[i++]);
    }
  }
  FUZZ_CHECK(rows.back().empty() && field.empty(), "last row not CRLF-terminated");
  rows.pop_back();
  return rows;
}

// What a text field should read back as.
std::string Defused(std::string text) {
  if (!text.empty() && std::string_view("=+-@\t\r").find(text.front()) != std::string::npos)
    text.insert(text.begin(), '\'');
  return text;
}

Sample MakeSample(FuzzedDataProvider& in) {
  Sample s;
  s.t_us = in.ConsumeIntegral<int64_t>();
  s.visible = in.ConsumeBool();
  for (double& v : s.tip) v = in.ConsumeFloatingPoint<double>();
  for (double& v : s.rotation) v = in.ConsumeFloatingPoint<double>();
  s.rms_mm = in.ConsumeFloatingPoint<double>();
  s.cameras = in.ConsumeRandomLengthString(32);
  s.view = in.ConsumeRandomLengthString(32);
  return s;
}

void CheckText(const std::string& got, const std::string& written) {
  FUZZ_CHECK(got == Defused(written), "text field '" + got + "' for '" + written + "'");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzedDataProvider in(data, size);
  SessionRecord session;
  session.id = in.ConsumeIntegral<int64_t>();
  session.trainee = in.ConsumeRandomLengthString(64);
  session.task = in.ConsumeRandomLengthString(64);
  std::vector<Sample> samples;
  while (in.remaining_bytes() > 0 && samples.size() < 16) samples.push_back(MakeSample(in));

  const std::vector<Row> rows = ReadCsv(PathToCsv(session, samples));
  FUZZ_CHECK(rows.size() == samples.size() + 1, "row count");
  for (size_t r = 0; r < rows.size(); ++r) FUZZ_CHECK(rows[r].size() == 15, "field count");
  for (size_t k = 0; k < samples.size(); ++k) {
    const Row& row = rows[k + 1];
    CheckText(row[1], session.trainee);
    CheckText(row[2], session.task);
    std::string cameras = samples[k].cameras;
    for (char& c : cameras)
      if (c == ',') c = ';';
    CheckText(row[13], cameras);
    CheckText(row[14], samples[k].view);
  }
  (void)station::server::sessions::PathToJson(samples);
  return 0;
}
