// The PLUS sequence metafile export, read back by an independent reader
// written from the format's description (MetaIO "Key = Value" header lines
// ending with ElementDataFile = LOCAL, then DimSize[0]*DimSize[1]*DimSize[2]
// bytes of MET_UCHAR pixels; PLUS's per-frame fields Seq_FrameNNNN_<Name>).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <map>
#include <random>
#include <sstream>

#include "server/sessions/path_export.h"

namespace station::server::sessions {
namespace {

struct Metafile {
  std::map<std::string, std::string> fields;
  std::string pixels;
};

// Splits the header at " = " per line; everything after the
// ElementDataFile line is pixel data.
Metafile ReadMetafile(const std::string& bytes) {
  Metafile out;
  size_t pos = 0;
  while (pos < bytes.size()) {
    const size_t end = bytes.find('\n', pos);
    EXPECT_NE(end, std::string::npos) << "header line without an end";
    if (end == std::string::npos) break;
    const std::string line = bytes.substr(pos, end - pos);
    pos = end + 1;
    const size_t eq = line.find(" = ");
    EXPECT_NE(eq, std::string::npos) << "not a Key = Value line: " << line;
    if (eq == std::string::npos) continue;
    const std::string key = line.substr(0, eq);
    EXPECT_EQ(out.fields.count(key), 0u) << "duplicate field " << key;
    out.fields[key] = line.substr(eq + 3);
    if (key == "ElementDataFile") break;
  }
  out.pixels = bytes.substr(pos);
  return out;
}

std::vector<double> Numbers(const std::string& text) {
  std::istringstream in(text);
  std::vector<double> v;
  double x = 0;
  while (in >> x) v.push_back(x);
  return v;
}

Eigen::Matrix4d Matrix(const std::string& text) {
  const auto v = Numbers(text);
  EXPECT_EQ(v.size(), 16u) << text;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (size_t i = 0; i < std::min<size_t>(16, v.size()); ++i) m(i / 4, i % 4) = v[i];
  return m;
}

std::string Frame(int i, const std::string& field) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "Seq_Frame%04d_%s", i, field.c_str());
  return buf;
}

TEST(PathToSequenceMetafile, ReadsBackAsAPlusTrackerSequence) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> u(-200, 200);
  std::vector<Sample> samples;
  for (int i = 0; i < 30; ++i) {
    Sample s;
    s.t_us = 1'765'000'000'000'000 + i * 33'333;
    s.visible = i % 7 != 3;
    const Eigen::Quaterniond q = Eigen::Quaterniond::UnitRandom();
    s.rotation[0] = q.w(), s.rotation[1] = q.x(), s.rotation[2] = q.y(), s.rotation[3] = q.z();
    s.tip[0] = u(rng), s.tip[1] = u(rng), s.tip[2] = u(rng);
    samples.push_back(s);
  }
  SessionRecord session;
  session.id = 12;
  session.trainee = "Ann\nLee";  // a newline must not break the header
  session.registration_json =
      R"({"ct_from_world":{"R":[[0,-1,0],[1,0,0],[0,0,1]],"t":[10,20,30]},"fre_mm":0.7,"source":"solved"})";
  const Eigen::Vector3d tip_in_tool(0, -3, 120);
  const Metafile mha =
      ReadMetafile(PathToSequenceMetafile(session, samples, {"probe", tip_in_tool}));

  EXPECT_EQ(mha.fields.at("ObjectType"), "Image");
  EXPECT_EQ(mha.fields.at("NDims"), "3");
  EXPECT_EQ(mha.fields.at("ElementType"), "MET_UCHAR");
  EXPECT_EQ(mha.fields.at("CompressedData"), "False");
  EXPECT_EQ(mha.fields.at("DimSize"), "1 1 30");
  EXPECT_EQ(mha.pixels.size(), 30u);  // 1 x 1 x 30 bytes after ElementDataFile = LOCAL
  EXPECT_EQ(mha.fields.at("StationTrainee"), "Ann Lee");
  // The registration: CT LPS from world, and RAS with x and y negated.
  Eigen::Matrix4d ct = Eigen::Matrix4d::Identity();
  ct.topLeftCorner<3, 3>() << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  ct.topRightCorner<3, 1>() << 10, 20, 30;
  EXPECT_TRUE(Matrix(mha.fields.at("TrackerToCTTransform")).isApprox(ct, 1e-12));
  const Eigen::Matrix4d ras = Eigen::Vector4d(-1, -1, 1, 1).asDiagonal() * ct;
  EXPECT_TRUE(Matrix(mha.fields.at("TrackerToRASTransform")).isApprox(ras, 1e-12));
  EXPECT_EQ(mha.fields.at("RegistrationFreMm"), "0.7");

  for (int i = 0; i < 30; ++i) {
    const Sample& s = samples[i];
    EXPECT_EQ(mha.fields.at(Frame(i, "FrameNumber")), std::to_string(i));
    // Seconds, microseconds exact.
    const std::string ts = mha.fields.at(Frame(i, "Timestamp"));
    const auto dot = ts.find('.');
    ASSERT_NE(dot, std::string::npos);
    EXPECT_EQ(std::stoll(ts.substr(0, dot)) * 1'000'000 + std::stoll(ts.substr(dot + 1)), s.t_us);
    const Eigen::Matrix4d tool = Matrix(mha.fields.at(Frame(i, "ProbeToTrackerTransform")));
    const Eigen::Matrix4d tip = Matrix(mha.fields.at(Frame(i, "ProbeTipToTrackerTransform")));
    const std::string status = mha.fields.at(Frame(i, "ProbeToTrackerTransformStatus"));
    EXPECT_EQ(mha.fields.at(Frame(i, "ProbeTipToTrackerTransformStatus")), status);
    if (!s.visible) {
      EXPECT_EQ(status, "INVALID") << "frame " << i;
      EXPECT_TRUE(tool.isIdentity());
      continue;
    }
    EXPECT_EQ(status, "OK") << "frame " << i;
    const Eigen::Vector3d want_tip(s.tip[0], s.tip[1], s.tip[2]);
    // The tool frame puts the tip offset on the recorded tip; the tip
    // frame's origin is the tip; both rotate by the recorded rotation.
    EXPECT_LT(((tool * tip_in_tool.homogeneous()).hnormalized() - want_tip).norm(), 1e-9);
    EXPECT_LT((tip.topRightCorner<3, 1>() - want_tip).norm(), 1e-12);
    const Eigen::Quaterniond q(s.rotation[0], s.rotation[1], s.rotation[2], s.rotation[3]);
    const Eigen::Matrix3d rotation = tool.topLeftCorner<3, 3>();
    EXPECT_TRUE(rotation.isApprox(q.toRotationMatrix(), 1e-12));
    EXPECT_EQ(tool.row(3), Eigen::RowVector4d(0, 0, 0, 1));
  }
  EXPECT_FALSE(mha.fields.count(Frame(30, "FrameNumber")));
}

TEST(PathToSequenceMetafile, GoesWithoutARegistrationItCannotRead) {
  SessionRecord session;
  session.registration_json = "not json";
  const Metafile mha = ReadMetafile(PathToSequenceMetafile(session, {}, {}));
  EXPECT_EQ(mha.fields.count("TrackerToCTTransform"), 0u);
  EXPECT_EQ(mha.fields.at("DimSize"), "1 1 0");
  EXPECT_TRUE(mha.pixels.empty());
}

}  // namespace
}  // namespace station::server::sessions
