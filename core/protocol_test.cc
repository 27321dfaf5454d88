// Tests of the protocol codec: round trips and every validation rule.
#include "core/protocol.h"

#include <gtest/gtest.h>

#include "tests/support/matchers.h"

namespace station::core {
namespace {

using ::testing::HasSubstr;

std::string ErrorOf(std::string_view text) {
  auto r = ParseAgentMessage(text);
  return r.ok() ? "" : r.error().message;
}

TEST(ParseAgentMessage, RoundTripsSpecExamples) {
  auto hello = ParseAgentMessage(
      R"({"type":"hello","camera":"left","width":1920,"height":1080,"fps":30,"agent":"pi-agent/1.0"})");
  ASSERT_TRUE(hello.ok());
  const auto& h = std::get<HelloMessage>(*hello);
  EXPECT_EQ(h.camera, "left");
  EXPECT_EQ(h.width, 1920);
  auto frame =
      ParseAgentMessage(R"({"type":"frame","camera":"left","seq":1234,"t_us":1765000000123456,
 "markers":[{"id":1,"u":812.4,"v":455.1,"area":310.0},{"id":3,"u":901.0,"v":470.7,"area":298.0}]})");
  ASSERT_TRUE(frame.ok()) << frame.error().message;
  const auto& f = std::get<FrameMessage>(*frame);
  EXPECT_EQ(f.t_us, 1765000000123456);
  ASSERT_EQ(f.markers.size(), 2u);
  EXPECT_DOUBLE_EQ(f.markers[1].v, 470.7);
  auto again = ParseAgentMessage(Encode(f));
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(std::get<FrameMessage>(*again).markers[0].u, 812.4);
  auto pong = ParseAgentMessage(Encode(PongMessage{5, 7}));
  ASSERT_TRUE(pong.ok());
  EXPECT_EQ(std::get<PongMessage>(*pong).agent_us, 7);
  auto empty = ParseAgentMessage(R"({"type":"frame","camera":"l","seq":0,"t_us":1,"markers":[]})");
  EXPECT_TRUE(empty.ok());
}

TEST(ParseAgentMessage, RejectsEveryInvalidInput) {
  EXPECT_THAT(ErrorOf("not json"), HasSubstr("malformed JSON"));
  EXPECT_THAT(ErrorOf("[1,2]"), HasSubstr("expected a JSON object"));
  EXPECT_THAT(ErrorOf(R"({"camera":"l"})"), HasSubstr("type"));
  EXPECT_THAT(ErrorOf(R"({"type":"launch"})"), HasSubstr("unknown type"));
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"frame","camera":"l","seq":1,"t_us":1,"markers":[{"id":1,"u":NaN,"v":1}]})"),
      HasSubstr("malformed JSON"));
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"frame","camera":"l","seq":1,"t_us":1,"markers":[{"id":1,"u":"x","v":1}]})"),
      HasSubstr("frame: markers[0].u: expected a number"));
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"frame","camera":"l","seq":1,"t_us":1,"markers":[{"id":1,"u":1e999,"v":1}]})"),
      HasSubstr("number overflow"));
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"frame","camera":"l","seq":1,"t_us":1,"markers":[{"id":1,"u":1,"v":1,"area":-2}]})"),
      HasSubstr("markers[0].area: must be >= 0"));
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"frame","camera":"l","seq":1,"t_us":1,"markers":[{"id":1,"u":1,"v":1,"quality":1.5}]})"),
      HasSubstr("markers[0].quality: must be 0..1"));
  EXPECT_THAT(ErrorOf(R"({"type":"hello","camera":"l","width":10,"height":10,"timestamps":"x"})"),
              HasSubstr("timestamps"));
  EXPECT_THAT(ErrorOf(R"({"type":"frame","camera":"l","seq":1.5,"t_us":1,"markers":[]})"),
              HasSubstr("seq: expected an integer"));
  EXPECT_THAT(ErrorOf(R"({"type":"frame","camera":"","seq":1,"t_us":1,"markers":[]})"),
              HasSubstr("camera"));
  EXPECT_THAT(ErrorOf(R"({"type":"hello","camera":"l","width":-1,"height":10})"),
              HasSubstr("width"));
  EXPECT_THAT(ErrorOf(std::string(70000, ' ') + "{}"), HasSubstr("exceeds the limit"));
  std::string deep(100, '[');
  EXPECT_THAT(ErrorOf("{\"type\":\"frame\",\"x\":" + deep + std::string(100, ']') + "}"),
              HasSubstr("nested deeper"));
}

TEST(ParseAgentMessage, PreviewExtension) {
  auto ok = ParseAgentMessage(
      R"({"type":"preview","camera":"left","seq":3,"width":480,"height":270,"jpeg_base64":"/9j/4AAQSkZJRgAB"})");
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  const auto& p = std::get<PreviewMessage>(*ok);
  EXPECT_EQ(p.camera, "left");
  EXPECT_EQ(p.seq, 3);
  EXPECT_EQ(p.width, 480);
  EXPECT_EQ(p.jpeg_base64, "/9j/4AAQSkZJRgAB");
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"preview","camera":"left","seq":3,"width":480,"height":270,"jpeg_base64":"iVBORw0KGgo="})"),
      HasSubstr("jpeg_base64: must be a base64 JPEG"));
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"preview","camera":"left","seq":3,"width":480,"height":270,"jpeg_base64":"/9j/4A"})"),
      HasSubstr("must be base64"));
  EXPECT_THAT(
      ErrorOf(
          R"({"type":"preview","camera":"left","seq":3,"width":0,"height":270,"jpeg_base64":"/9j/4AAQSkZJRgAB"})"),
      HasSubstr("width"));
  EXPECT_THAT(ErrorOf(R"({"type":"preview","camera":"left","seq":3,"width":4,"height":3})"),
              HasSubstr("jpeg_base64"));
}

TEST(EncodePreview, RoundTripsThroughTheDecoder) {
  const PreviewMessage in{"left", 42, 480, 270, "/9j/4AAQSkZJRgABAQ=="};
  const std::string text = Encode(in);
  EXPECT_THAT(text, HasSubstr("\"type\":\"preview\""));
  auto out = ParseAgentMessage(text);
  ASSERT_TRUE(out.ok()) << out.error().message;
  const auto& p = std::get<PreviewMessage>(*out);
  EXPECT_EQ(p.camera, in.camera);
  EXPECT_EQ(p.seq, in.seq);
  EXPECT_EQ(p.width, in.width);
  EXPECT_EQ(p.height, in.height);
  EXPECT_EQ(p.jpeg_base64, in.jpeg_base64);
}

// seq and clock readings near INT64_MAX would overflow the server's
// arithmetic (gaps in seq, the ping/pong offset): bounded to 2^53 - 1.
TEST(ParseAgentMessage, BoundsCountersAndClockReadings) {
  const std::string max = std::to_string(kMaxProtocolInteger);
  const std::string over = std::to_string(kMaxProtocolInteger + 1);
  auto frame = [](const std::string& seq, const std::string& t) {
    return R"({"type":"frame","camera":"left","seq":)" + seq + R"(,"t_us":)" + t +
           R"(,"markers":[]})";
  };
  EXPECT_TRUE(ParseAgentMessage(frame(max, max)).ok());
  for (const auto& text :
       {frame(over, "1"), frame("9223372036854775807", "1"), frame("1", over),
        std::string(R"({"type":"pong","server_us":1,"agent_us":9223372036854775807})"),
        std::string(R"({"type":"pong","server_us":1,"agent_us":-9223372036854775807})"),
        std::string(R"({"type":"pong","server_us":)") + over + R"(,"agent_us":1})"}) {
    auto parsed = ParseAgentMessage(text);
    ASSERT_FALSE(parsed.ok()) << text;
    EXPECT_NE(parsed.error().message.find("2^53-1"), std::string::npos) << parsed.error().message;
  }
  EXPECT_FALSE(ParseServerToAgentMessage(R"({"type":"ping","server_us":)" + over + "}").ok());
}

TEST(CheckCaptureTime, RefusesTimesFarFromTheServersClock) {
  FrameMessage f;
  f.camera = "left";
  const int64_t now = 1'765'000'000'000'000;
  for (int64_t dt : {int64_t{0}, int64_t{999'000}, int64_t{-9'000'000}}) {
    f.t_us = now + dt;
    EXPECT_TRUE(CheckCaptureTime(f, now).ok()) << dt;
  }
  f.t_us = now + 1'500'000;
  auto ahead = CheckCaptureTime(f, now);
  ASSERT_FALSE(ahead.ok());
  EXPECT_NE(ahead.error().message.find("1.500 s ahead of the server's clock"), std::string::npos)
      << ahead.error().message;
  EXPECT_NE(ahead.error().message.find("'left'"), std::string::npos);
  f.t_us = now - 11'000'000;
  auto behind = CheckCaptureTime(f, now);
  ASSERT_FALSE(behind.ok());
  EXPECT_NE(behind.error().message.find("11.000 s behind"), std::string::npos);
  f.t_us = 0;  // an agent clock that never synchronised
  EXPECT_FALSE(CheckCaptureTime(f, now).ok());
  f.t_us = now + 300'000;
  EXPECT_FALSE(CheckCaptureTime(f, now, {.max_ahead_us = 200'000}).ok());
}

TEST(ValidateFrameForImage, RejectsPixelsOutsideTheImage) {
  FrameMessage f{"left", 1, 1, {{1, 100, 100, 10}, {2, 1919.4, 1079.4, 5}}};
  EXPECT_TRUE(ValidateFrameForImage(f, 1920, 1080).ok());
  f.markers.push_back({3, 1920.0, 5, 5});
  auto s = ValidateFrameForImage(f, 1920, 1080);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(s.error().message, HasSubstr("markers[2]"));
  EXPECT_THAT(s.error().message, HasSubstr("outside"));
}

TEST(PoseMessage, EncodesSpecFieldsAndParsesBack) {
  PoseMessage p;
  p.t_us = 42;
  p.visible = true;
  p.tip = {271.3, -18.2, 31.0};
  p.rotation = Eigen::Quaterniond(-0.99, -0.01, -0.02, -0.10);  // encoded with w >= 0
  p.rms_mm = 0.21;
  p.cameras = {"left", "right"};
  p.latency_us = 850;
  const std::string text = Encode(p);
  const auto j = nlohmann::json::parse(text);
  EXPECT_EQ(j["type"], "pose");
  EXPECT_GT(j["rotation"][0].get<double>(), 0);
  auto back = ParsePoseMessage(text);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_TRUE(back->visible);
  EXPECT_DOUBLE_EQ(back->tip.x(), 271.3);
  EXPECT_EQ(back->cameras.size(), 2u);

  PoseMessage hidden;
  const auto h = nlohmann::json::parse(Encode(hidden));
  EXPECT_FALSE(h["visible"].get<bool>());
  EXPECT_FALSE(h.contains("tip"));
}

TEST(ParseBrowserMessage, ViewAndShot) {
  auto v = ParseBrowserMessage(R"({"type":"view","id":"ap"})");
  ASSERT_TRUE(v.ok());
  EXPECT_EQ(std::get<ViewMessage>(*v).id, "ap");
  auto s = ParseBrowserMessage(R"({"type":"shot","view":"lat"})");
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(std::get<ShotMessage>(*s).view, "lat");
  EXPECT_FALSE(ParseBrowserMessage(R"({"type":"shot"})").ok());
}

TEST(ParseBrowserMessage, CarmAnglesAreOptionalBothOrNeitherAndInRange) {
  EXPECT_FALSE(std::get<ViewMessage>(*ParseBrowserMessage(R"({"type":"view","id":"ap"})")).angles);
  auto v = ParseBrowserMessage(R"({"type":"view","id":"custom","orbital":23.5,"angular":-4})");
  ASSERT_TRUE(v.ok()) << v.error().message;
  const auto& angles = std::get<ViewMessage>(*v).angles;
  ASSERT_TRUE(angles);
  EXPECT_DOUBLE_EQ(angles->orbital_deg, 23.5);
  EXPECT_DOUBLE_EQ(angles->angular_deg, -4);
  auto s = ParseBrowserMessage(R"({"type":"shot","view":"custom","orbital":-90,"angular":90})");
  ASSERT_TRUE(s.ok());
  EXPECT_DOUBLE_EQ(std::get<ShotMessage>(*s).angles->angular_deg, 90);
  // Round trip through Encode.
  auto back = ParseBrowserMessage(Encode(std::get<ViewMessage>(*v)));
  ASSERT_TRUE(back.ok());
  EXPECT_DOUBLE_EQ(std::get<ViewMessage>(*back).angles->orbital_deg, 23.5);

  auto one = ParseBrowserMessage(R"({"type":"view","id":"custom","orbital":10})");
  ASSERT_FALSE(one.ok());
  EXPECT_NE(one.error().message.find("angular"), std::string::npos) << one.error().message;
  auto far = ParseBrowserMessage(R"({"type":"view","id":"custom","orbital":10,"angular":91})");
  ASSERT_FALSE(far.ok());
  EXPECT_NE(far.error().message.find("[-90, 90]"), std::string::npos) << far.error().message;
  EXPECT_FALSE(ParseBrowserMessage(R"({"type":"view","id":"c","orbital":"x","angular":0})").ok());
}

TEST(ParseServerToAgentMessage, PingConfigError) {
  auto p = ParseServerToAgentMessage(Encode(PingMessage{99}));
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(std::get<PingMessage>(*p).server_us, 99);
  auto c = ParseServerToAgentMessage(R"({"type":"config","hsv":{"1":[30,10,30,100,230,200]}})");
  ASSERT_TRUE(c.ok());
  EXPECT_TRUE(std::get<ConfigMessage>(*c).body.contains("hsv"));
  auto e = ParseServerToAgentMessage(Encode(ErrorMessage{"bad"}));
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(std::get<ErrorMessage>(*e).message, "bad");
}

// ---- session and registration events, camera status ----

TEST(SessionEvent, EncodesTheSessionWithTypeAndEventAndParsesBack) {
  SessionEventMessage m{
      "started", {{"id", 7}, {"trainee", "Ann"}, {"state", "recording"}, {"metrics", nullptr}}};
  const std::string text = Encode(m);
  const auto j = nlohmann::json::parse(text);
  EXPECT_EQ(j.at("type"), "session");
  EXPECT_EQ(j.at("event"), "started");
  EXPECT_EQ(j.at("id"), 7);
  EXPECT_EQ(j.at("state"), "recording");
  auto back = ParseSessionEvent(text);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->event, "started");
  EXPECT_EQ(back->session, m.session);
  // Bad UTF-8 in a user's text is replaced, never thrown on.
  m.session["trainee"] = "A\xff";
  EXPECT_TRUE(nlohmann::json::accept(Encode(m)));
}

TEST(LiveAuthMessage, ParsesATokenAndRejectsBadOnes) {
  auto ok = ParseLiveAuthMessage(R"({"type":"auth","token":"abc123"})");
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  EXPECT_EQ(ok->token, "abc123");
  for (const char* bad : {R"({"type":"auth","token":""})", R"({"type":"auth","token":"a b"})",
                          R"({"type":"auth"})", R"({"type":"view","id":"ap"})"}) {
    EXPECT_FALSE(ParseLiveAuthMessage(bad).ok()) << bad;
  }
  EXPECT_FALSE(
      ParseLiveAuthMessage(R"({"type":"auth","token":")" + std::string(257, 'a') + "\"}").ok());
}

TEST(SessionEvent, RedactedKeepsOnlyIdStateAndMode) {
  const SessionEventMessage m{"stopped",
                              {{"id", 3},
                               {"state", "stopped"},
                               {"mode", "realistic"},
                               {"trainee", "Bob"},
                               {"task", "t"},
                               {"instructor", "ann"},
                               {"metrics", {{"shots", 2}}}}};
  EXPECT_EQ(nlohmann::json::parse(EncodeRedacted(m)), (nlohmann::json{{"type", "session"},
                                                                      {"event", "stopped"},
                                                                      {"id", 3},
                                                                      {"state", "stopped"},
                                                                      {"mode", "realistic"}}));
  auto parsed = ParseSessionEvent(EncodeRedacted(m));  // still a valid session event
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  EXPECT_FALSE(parsed->session.contains("trainee"));
}

TEST(SessionEvent, RejectsBadInput) {
  EXPECT_FALSE(ParseSessionEvent(R"({"type":"registration","source":"solved","fre_mm":1})").ok());
  auto event = ParseSessionEvent(R"({"type":"session","event":"paused","id":1})");
  ASSERT_FALSE(event.ok());
  EXPECT_THAT(event.error().message, HasSubstr("event"));
  auto id = ParseSessionEvent(R"({"type":"session","event":"stopped"})");
  ASSERT_FALSE(id.ok());
  EXPECT_THAT(id.error().message, HasSubstr("id"));
  EXPECT_FALSE(ParseSessionEvent(R"({"type":"session","event":"stopped","id":0})").ok());
  EXPECT_FALSE(ParseSessionEvent("not json").ok());
}

TEST(RegistrationEvent, RoundTripAndBadInput) {
  const std::string text = Encode(RegistrationEventMessage{"solved", 0.42});
  EXPECT_EQ(text, R"({"fre_mm":0.42,"source":"solved","type":"registration"})");
  auto back = ParseRegistrationEvent(text);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->source, "solved");
  EXPECT_DOUBLE_EQ(back->fre_mm, 0.42);
  EXPECT_FALSE(ParseRegistrationEvent(R"({"type":"registration","source":"x","fre_mm":1})").ok());
  EXPECT_FALSE(ParseRegistrationEvent(R"({"type":"registration","source":"file"})").ok());
  EXPECT_FALSE(
      ParseRegistrationEvent(R"({"type":"registration","source":"file","fre_mm":-1})").ok());
  EXPECT_FALSE(ParseRegistrationEvent(R"({"type":"session","event":"started","id":1})").ok());
}

TEST(CameraStatus, OneEncoderForTheCamerasMessage) {
  CameraStatus c{"left", true, 29.5, 100, 2, -150, 4, 12, false, "arrival"};
  const auto entry = CameraStatusToJson(c);
  EXPECT_EQ(entry, nlohmann::json::parse(R"({"name":"left","connected":true,"fps":29.5,
      "frames":100,"dropped_frames":2,"clock_offset_us":-150,"markers_seen":4,
      "last_frame_age_ms":12,"calibrated":false,"timestamps":"arrival",
      "timestamp_source":"arrival"})"));
  const auto message = nlohmann::json::parse(Encode(CamerasMessage{{c}}));
  EXPECT_EQ(message.at("type"), "cameras");
  EXPECT_EQ(message.at("cameras"), nlohmann::json::array({entry}));
}

// Spec section 6: several markers may share an id; each may carry a quality.
TEST(ProtocolTest, FrameWithSharedIdsAndQualityRoundTrips) {
  FrameMessage f{"left", 3, 10, {{1, 10.5, 20.25, 30.0, 0.875}, {1, 40, 50, 31, {}}}};
  auto parsed = ParseAgentMessage(Encode(f));
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  const auto& back = std::get<FrameMessage>(*parsed);
  ASSERT_EQ(back.markers.size(), 2u);
  EXPECT_EQ(back.markers[1].id, 1);
  ASSERT_TRUE(back.markers[0].quality.has_value());
  EXPECT_DOUBLE_EQ(*back.markers[0].quality, 0.875);
  EXPECT_FALSE(back.markers[1].quality.has_value());
}

TEST(ProtocolTest, HelloTimestampSourceRoundTrips) {
  HelloMessage h{"left", 640, 480, 30, "pi-agent/1.0", "sensor"};
  auto parsed = ParseAgentMessage(Encode(h));
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  EXPECT_EQ(std::get<HelloMessage>(*parsed).timestamp_source, "sensor");
  h.timestamp_source.clear();
  EXPECT_EQ(Encode(h).find("timestamps"), std::string::npos);
}

TEST(ProtocolTest, StillRequestRoundTripsAndRejectsForeignUploads) {
  StillRequestMessage m{"cap-1", "/api/captures/cap-1/stills/left"};
  auto parsed = ParseServerToAgentMessage(Encode(m));
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  EXPECT_EQ(std::get<StillRequestMessage>(*parsed).upload, m.upload);
  auto bad =
      ParseServerToAgentMessage(R"({"type":"still","capture":"c","upload":"http://elsewhere/x"})");
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.error().message, HasSubstr("upload"));
}

TEST(ProtocolTest, InvisiblePoseCarriesReasonAndMarkersSeen) {
  PoseMessage p;
  p.visible = false;
  p.reason = "marker 3 seen by one camera";
  p.markers_seen = {{"left", 4}, {"right", 3}};
  auto parsed = ParsePoseMessage(Encode(p));
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  EXPECT_EQ(parsed->reason, p.reason);
  EXPECT_EQ(parsed->markers_seen, p.markers_seen);
}
}  // namespace
}  // namespace station::core
