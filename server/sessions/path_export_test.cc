// Tests of the path exports: the spec's JSON shape and RFC 4180 CSV.
#include "server/sessions/path_export.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

namespace station::server::sessions {
namespace {

Sample Visible(int64_t t_us) {
  Sample s;
  s.t_us = t_us;
  s.visible = true;
  s.tip[0] = 271.3;
  s.tip[1] = -18.2;
  s.tip[2] = 31.0;
  s.rotation[0] = 0.99;
  s.rotation[3] = 0.1;
  s.rms_mm = 0.21;
  s.cameras = "left,right";
  s.view = "ap";
  return s;
}

// A minimal RFC 4180 reader: rows of fields, CRLF record ends, quoted fields
// with doubled quotes. Used to prove the writer round-trips.
std::vector<std::vector<std::string>> ParseCsv(const std::string& text) {
  std::vector<std::vector<std::string>> rows(1);
  std::string field;
  bool quoted = false, in_quotes = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_quotes) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') {
        field += '"';
        ++i;
      } else if (c == '"') {
        in_quotes = false;
      } else {
        field += c;
      }
    } else if (c == '"' && field.empty() && !quoted) {
      in_quotes = quoted = true;
    } else if (c == ',') {
      rows.back().push_back(field);
      field.clear();
      quoted = false;
    } else if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') {
      rows.back().push_back(field);
      field.clear();
      quoted = false;
      rows.emplace_back();
      ++i;
    } else {
      field += c;
    }
  }
  if (rows.back().empty()) rows.pop_back();
  return rows;
}

TEST(PathToJson, MatchesTheSpecShape) {
  Sample hidden;
  hidden.t_us = 5;
  const std::vector<Sample> samples = {Visible(1765000000123456), hidden};
  const auto j = nlohmann::json::parse(PathToJson(samples));
  ASSERT_TRUE(j.is_array());
  ASSERT_EQ(j.size(), 1u);  // the invisible sample has no tip
  EXPECT_EQ(j[0]["t_us"], 1765000000123456);
  EXPECT_EQ(j[0]["tip"], nlohmann::json({271.3, -18.2, 31.0}));
  EXPECT_EQ(j[0]["rotation"], nlohmann::json({0.99, 0.0, 0.0, 0.1}));
  EXPECT_EQ(j[0]["rms_mm"], 0.21);
  EXPECT_EQ(j[0]["cameras"], nlohmann::json({"left", "right"}));
  EXPECT_EQ(PathToJson({}), "[]");
}

TEST(CsvField, QuotesAndEscapes) {
  EXPECT_EQ(CsvField("plain"), "plain");
  EXPECT_EQ(CsvField(""), "");
  EXPECT_EQ(CsvField("a,b"), "\"a,b\"");
  EXPECT_EQ(CsvField("say \"hi\""), "\"say \"\"hi\"\"\"");
  EXPECT_EQ(CsvField("two\nlines"), "\"two\nlines\"");
  EXPECT_EQ(CsvField("cr\rlf"), "\"cr\rlf\"");
  EXPECT_EQ(CsvField("Zoë 李"), "Zoë 李");
}

TEST(CsvField, DefusesFormulas) {
  EXPECT_EQ(CsvField("=HYPERLINK(\"x\")"), "\"'=HYPERLINK(\"\"x\"\")\"");
  EXPECT_EQ(CsvField("+1"), "'+1");
  EXPECT_EQ(CsvField("-2+3"), "'-2+3");
  EXPECT_EQ(CsvField("@SUM(A1)"), "'@SUM(A1)");
  EXPECT_EQ(CsvField("\tx"), "'\tx");
  EXPECT_EQ(CsvField("a=b"), "a=b");
}

TEST(PathToCsv, RoundTripsTrickyNames) {
  SessionRecord session;
  session.id = 7;
  session.trainee = "Zoë \"Z\" O'Neil, 李\nsecond line";
  session.task = "=cmd|' /C calc'!A0";
  Sample hidden;
  hidden.t_us = 1765000000200000;
  hidden.cameras = "left";
  const std::vector<Sample> samples = {Visible(1765000000123456), hidden};
  const std::string csv = PathToCsv(session, samples);
  const auto rows = ParseCsv(csv);
  ASSERT_EQ(rows.size(), 3u);
  ASSERT_EQ(rows[0].size(), 15u);
  EXPECT_EQ(rows[0][0], "session");
  EXPECT_EQ(rows[0][14], "view");
  ASSERT_EQ(rows[1].size(), 15u);
  EXPECT_EQ(rows[1][0], "7");
  EXPECT_EQ(rows[1][1], session.trainee);
  EXPECT_EQ(rows[1][2], "'" + session.task);  // defused, otherwise intact
  EXPECT_EQ(rows[1][3], "1765000000123456");
  EXPECT_EQ(rows[1][4], "1");
  EXPECT_EQ(rows[1][5], "271.3");
  EXPECT_EQ(rows[1][6], "-18.2");
  EXPECT_EQ(rows[1][8], "0.99");
  EXPECT_EQ(rows[1][12], "0.21");
  EXPECT_EQ(rows[1][13], "left;right");
  EXPECT_EQ(rows[1][14], "ap");
  ASSERT_EQ(rows[2].size(), 15u);
  EXPECT_EQ(rows[2][4], "0");
  EXPECT_EQ(rows[2][5], "");  // no pose when not visible
  EXPECT_EQ(rows[2][13], "left");
  EXPECT_EQ(csv.substr(csv.size() - 2), "\r\n");
}

TEST(PathToCsv, HeaderOnlyForNoSamples) {
  SessionRecord session;
  EXPECT_EQ(ParseCsv(PathToCsv(session, {})).size(), 1u);
}

}  // namespace
}  // namespace station::server::sessions
