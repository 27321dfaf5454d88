// The agent loop end to end on the synthetic source, and the pi-agent
// command line's errors.
#include "pi-agent/agent_runner.h"

#include <gtest/gtest.h>
#include <sys/socket.h>
#include <sys/wait.h>

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <future>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <thread>

#include "core/files.h"

namespace station::agent {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

std::filesystem::path TempDir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / (name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

// A .cam.json for a w x h camera (f 600 px per 640 px of width, some barrel).
std::filesystem::path WriteIntrinsics(const std::filesystem::path& dir, int w, int h) {
  core::CameraIntrinsicsFile file;
  file.name = "left";
  file.intrinsics.width = w;
  file.intrinsics.height = h;
  const double f = 600.0 * w / 640.0;
  file.intrinsics.K << f, 0, w / 2.0, 0, f, h / 2.0, 0, 0, 1;
  file.intrinsics.distortion.k1 = -0.1;
  const auto path = dir / "left.cam.json";
  std::ofstream(path) << core::EncodeCameraIntrinsics(file);
  return path;
}

TEST(RunAgent, RecordsFramesOfTheSimulatedProbe) {
  const auto dir = TempDir("agent_run");
  AgentOptions o;
  o.source =
      "sim:width=640,height=480,frames=6,distance=400,decoys=2,gt=" + (dir / "gt.jsonl").string();
  o.out = (dir / "rec.jsonl").string();
  std::atomic<bool> stop{false};
  auto stats = RunAgent(o, stop);
  ASSERT_TRUE(stats.ok()) << stats.error().message;
  EXPECT_EQ(stats->frames, 6);
  EXPECT_GT(stats->segment_ms_mean, 0);
  EXPECT_GE(stats->segment_ms_p99, stats->segment_ms_mean * 0.5);
  const auto j = nlohmann::json::parse(stats->ToJson());
  EXPECT_EQ(j.size(), 4u);
  for (const char* key : {"frames", "segment_ms_mean", "segment_ms_p99", "fps"})
    EXPECT_TRUE(j.contains(key)) << key;

  std::ifstream rec(o.out), gt((dir / "gt.jsonl").string());
  std::string line, truth_line;
  int n = 0, markers = 0;
  while (std::getline(rec, line) && std::getline(gt, truth_line)) {
    auto msg = core::ParseAgentMessage(line);
    ASSERT_TRUE(msg.ok()) << msg.error().message;
    const auto& frame = std::get<core::FrameMessage>(*msg);
    EXPECT_EQ(frame.camera, "left");
    EXPECT_EQ(frame.seq, n);
    EXPECT_TRUE(core::ValidateFrameForImage(frame, 640, 480).ok());
    const auto truth = nlohmann::json::parse(truth_line);
    for (const auto& m : frame.markers) {
      for (const auto& t : truth["markers"]) {
        if (t["id"] == m.id) {
          EXPECT_NEAR(m.u, t["u"].get<double>(), 0.3);
          EXPECT_NEAR(m.v, t["v"].get<double>(), 0.3);
        }
      }
      ++markers;
    }
    ++n;
  }
  EXPECT_EQ(n, 6);
  EXPECT_GE(markers, 20);
  std::filesystem::remove_all(dir);
}

TEST(RunAgent, StopsOnRequestAndKeepsTheRecording) {
  const auto dir = TempDir("agent_stop");
  AgentOptions o;
  o.source = "sim:width=320,height=240";  // endless
  o.out = (dir / "rec.jsonl").string();
  std::atomic<bool> stop{true};  // as if SIGINT arrived at once
  auto stats = RunAgent(o, stop);
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->frames, 0);
  EXPECT_TRUE(std::filesystem::exists(o.out));
  std::filesystem::remove_all(dir);
}

TEST(RunAgent, BadInputsAreOneLineErrors) {
  const auto dir = TempDir("agent_bad");
  std::atomic<bool> stop{false};
  const auto error = [&](AgentOptions o) {
    auto r = RunAgent(o, stop);
    return r.ok() ? std::string("(ran)") : r.error().message;
  };
  AgentOptions o;
  o.source = (dir / "missing").string();
  EXPECT_NE(error(o).find("no such file"), std::string::npos);
  o.source = dir.string();  // an empty folder
  EXPECT_NE(error(o).find("no .png"), std::string::npos);
  o.source = "sim:noise=x";
  EXPECT_NE(error(o).find("noise"), std::string::npos);
  { std::ofstream(dir / "bad.json") << "{\"markers\": [\n{\"id\": 1, \"h\": [0, 900]}\n]}"; }
  o.source = "sim:frames=1";
  o.config = (dir / "bad.json").string();
  const std::string e = error(o);
  EXPECT_NE(e.find("bad.json:2"), std::string::npos) << e;
  EXPECT_NE(e.find("markers[0].h"), std::string::npos) << e;
  o.config.clear();
  o.out = (dir / "no-dir" / "rec.jsonl").string();
  EXPECT_NE(error(o).find("does not exist"), std::string::npos);
  o.out.clear();
  o.server = "http://x";
  EXPECT_NE(error(o).find("ws://"), std::string::npos);
  o.server.clear();
  o.pace = "sometimes";
  EXPECT_NE(error(o).find("--pace"), std::string::npos);
  o.pace = "auto";
  o.intrinsics = (dir / "missing.cam.json").string();
  EXPECT_NE(error(o).find("missing.cam.json"), std::string::npos);
  o.source = "sim:width=320,height=240,frames=1";
  o.intrinsics = WriteIntrinsics(dir, 640, 480).string();
  const std::string size = error(o);
  EXPECT_NE(size.find("calibrated at 640x480, but the source's frames are 320x240"),
            std::string::npos)
      << size;
  std::filesystem::remove_all(dir);
}

TEST(RunAgent, TakesTheLensFromIntrinsicsAtTheFrameSize) {
  const auto dir = TempDir("agent_lens");
  AgentOptions o;
  o.source = "sim:width=640,height=480,frames=3,distance=400";
  o.intrinsics = WriteIntrinsics(dir, 640, 480).string();
  o.out = (dir / "rec.jsonl").string();
  std::atomic<bool> stop{false};
  auto stats = RunAgent(o, stop);
  ASSERT_TRUE(stats.ok()) << stats.error().message;
  EXPECT_EQ(stats->frames, 3);
  std::filesystem::remove_all(dir);
}

TEST(RunAgent, ReadsAnImageFolderInNameOrder) {
  const auto dir = TempDir("agent_folder");
  {
    // Two frames written by the synthetic source itself.
    AgentOptions o;
    auto src = OpenFrameSource("sim:width=320,height=240,frames=2,distance=250", SourceOptions{});
    ASSERT_TRUE(src.ok());
    for (int i = 0; i < 2; ++i) {
      auto f = (*src)->Next();
      ASSERT_TRUE(f.ok() && f->has_value());
      cv::imwrite((dir / ("frame" + std::to_string(i) + ".png")).string(), (*f)->bgr);
    }
    std::ofstream(dir / "notes.txt") << "ignored";
  }
  auto src = OpenFrameSource(dir.string(), SourceOptions{});
  ASSERT_TRUE(src.ok()) << src.error().message;
  EXPECT_EQ((*src)->width(), 320);
  int frames = 0;
  while (true) {
    auto f = (*src)->Next();
    ASSERT_TRUE(f.ok());
    if (!f->has_value()) break;
    ++frames;
  }
  EXPECT_EQ(frames, 2);
  std::filesystem::remove_all(dir);
}

TEST(RunAgent, ReadsAVideoFileAndFindsTheMarkers) {
  // Six synthetic frames with ground truth, written as an MJPEG AVI by
  // OpenCV's built-in writer (no codec package needed), read back as a
  // video-file source: lossy, so centroids within 0.75 px of the truth
  // and 0.3 px rms. The tolerance is the codec's: quality-90 JPEG with
  // half-resolution chroma moves a marker's rim by up to a pixel, and
  // decoders differ in their IDCT's rounding (worst seen: 0.26 px on amd64,
  // 0.50 px on arm64 under qemu). A segmentation bias (a lost limb, a
  // wrong edge weight) moves a centroid by a pixel or more and still fails.
  const auto dir = TempDir("agent_video");
  const std::string video = (dir / "probe.avi").string();
  const std::string truth_path = (dir / "gt.jsonl").string();
  {
    auto src = OpenFrameSource(
        "sim:width=640,height=480,frames=6,distance=400,noise=1,gt=" + truth_path, SourceOptions{});
    ASSERT_TRUE(src.ok()) << src.error().message;
    cv::VideoWriter writer(video, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                           30.0, cv::Size(640, 480));
    ASSERT_TRUE(writer.isOpened()) << "OpenCV's MJPEG writer is not available";
    writer.set(cv::VIDEOWRITER_PROP_QUALITY, 90);
    for (int i = 0; i < 6; ++i) {
      auto f = (*src)->Next();
      ASSERT_TRUE(f.ok() && f->has_value());
      writer.write((*f)->bgr);
    }
  }
  // JPEG's half-resolution chroma leaves marker rims ~1.1-1.3 px ragged:
  // compressed sources need a looser edge test than raw frames (the default
  // 1.0 px drops about half of these markers; docs/pi-agent.md).
  const std::string config = (dir / "compressed.json").string();
  std::ofstream(config)
      << R"({"markers":[{"id":1,"max_edge_error":2.0,"min_circularity":0.88},{"id":2,"max_edge_error":2.0,"min_circularity":0.88},)"
      << R"({"id":3,"max_edge_error":2.0,"min_circularity":0.88},{"id":4,"max_edge_error":2.0,"min_circularity":0.88}]})";
  AgentOptions o;
  o.source = video;
  o.config = config;
  o.out = (dir / "rec.jsonl").string();
  std::atomic<bool> stop{false};
  auto stats = RunAgent(o, stop);
  ASSERT_TRUE(stats.ok()) << stats.error().message;
  EXPECT_EQ(stats->frames, 6);
  std::ifstream rec(o.out), gt(truth_path);
  std::string line, truth_line;
  int matched = 0;
  double sum_sq = 0;
  while (std::getline(rec, line) && std::getline(gt, truth_line)) {
    auto msg = core::ParseAgentMessage(line);
    ASSERT_TRUE(msg.ok()) << msg.error().message;
    const auto truth = nlohmann::json::parse(truth_line);
    for (const auto& m : std::get<core::FrameMessage>(*msg).markers) {
      for (const auto& t : truth["markers"]) {
        if (t["id"] != m.id) continue;
        const double du = m.u - t["u"].get<double>(), dv = m.v - t["v"].get<double>();
        EXPECT_LE(std::abs(du), 0.75) << "marker " << m.id;
        EXPECT_LE(std::abs(dv), 0.75) << "marker " << m.id;
        sum_sq += du * du + dv * dv;
        ++matched;
      }
    }
  }
  EXPECT_GE(matched, 20);                                    // of 24 markers in 6 frames
  EXPECT_LE(std::sqrt(sum_sq / std::max(matched, 1)), 0.3);  // amd64: 0.16 px
  std::filesystem::remove_all(dir);
}

// Runs the pi-agent executable; returns its exit status, stdout and stderr.
struct CliRun {
  int status = -1;
  std::string out, err;
};
CliRun RunCli(const std::string& args) {
  const char* bin = std::getenv("STATION_BINARY_DIR");
  const auto dir = TempDir("agent_cli");
  const std::string cmd = std::string(bin ? bin : "build/dev") + "/bin/pi-agent " + args + " >" +
                          (dir / "out").string() + " 2>" + (dir / "err").string();
  const int rc = std::system(cmd.c_str());
  CliRun r;
  r.status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  std::ifstream o(dir / "out"), e(dir / "err");
  r.out.assign(std::istreambuf_iterator<char>(o), {});
  r.err.assign(std::istreambuf_iterator<char>(e), {});
  std::filesystem::remove_all(dir);
  return r;
}

// A server on 127.0.0.1:0 that takes the agent's WebSocket, asks it for a
// still and receives the upload. The acceptor is shut down at teardown so a
// failing test cannot hang.
class StillServer {
 public:
  StillServer() : acceptor_(ioc_, tcp::endpoint(net::ip::make_address("127.0.0.1"), 0)) {
    thread_ = std::thread([this] {
      try {
        Serve();
      } catch (const std::exception& e) {
        error = e.what();
      }
    });
  }
  ~StillServer() {
    ::shutdown(acceptor_.native_handle(), SHUT_RDWR);
    if (thread_.joinable()) thread_.join();
  }
  std::string url() const {
    return "ws://127.0.0.1:" + std::to_string(acceptor_.local_endpoint().port());
  }
  std::future<http::request<http::string_body>> upload() { return upload_.get_future(); }
  std::string error;

 private:
  void Serve() {
    tcp::socket socket(ioc_);
    acceptor_.accept(socket);
    beast::flat_buffer buffer;
    http::request<http::string_body> upgrade;
    http::read(socket, buffer, upgrade);
    websocket::stream<tcp::socket> ws(std::move(socket));
    ws.accept(upgrade);
    ws.read(buffer);  // hello
    buffer.consume(buffer.size());
    ws.text(true);
    ws.write(net::buffer(std::string(
        R"({"type":"still","capture":"board-1","upload":"/api/captures/board-1/stills/left"})")));
    // The frames keep coming on the WebSocket meanwhile.
    std::thread reader([&ws] {
      beast::flat_buffer b;
      beast::error_code ec;
      while (!ec) {
        ws.read(b, ec);
        b.consume(b.size());
      }
    });
    tcp::socket post(ioc_);
    beast::error_code ec;
    acceptor_.accept(post, ec);
    if (!ec) {
      beast::flat_buffer b;
      http::request_parser<http::string_body> parser;
      parser.body_limit(64 << 20);
      http::read(post, b, parser, ec);
      if (!ec) {
        http::response<http::string_body> res{http::status::created, 11};
        res.body() = R"({"still":"left-0001.png"})";
        res.prepare_payload();
        http::write(post, res, ec);
        upload_.set_value(parser.release());
      }
    }
    reader.join();
  }

  net::io_context ioc_;
  tcp::acceptor acceptor_;
  std::promise<http::request<http::string_body>> upload_;
  std::thread thread_;
};

TEST(RunAgent, UploadsAFullResolutionStillWhenAsked) {
  StillServer server;
  auto upload = server.upload();
  AgentOptions o;
  o.server = server.url();
  o.token = "agent-secret";
  o.source = "sim:width=800,height=600,distance=400";
  o.connect_timeout_s = 1.0;
  std::atomic<bool> stop{false};
  auto run = std::async(std::launch::async, [&] { return RunAgent(o, stop); });
  const bool arrived = upload.wait_for(std::chrono::seconds(20)) == std::future_status::ready;
  stop = true;
  auto stats = run.get();
  ASSERT_TRUE(arrived) << server.error;
  ASSERT_TRUE(stats.ok()) << stats.error().message;
  const auto req = upload.get();
  EXPECT_EQ(req.target(), "/api/captures/board-1/stills/left");
  EXPECT_EQ(req[http::field::authorization], "Bearer agent-secret");
  EXPECT_EQ(req[http::field::content_type], "image/png");
  const std::vector<uchar> bytes(req.body().begin(), req.body().end());
  const cv::Mat image = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(image.empty());
  // The source's own resolution, colour, and the scene in it (not a blank).
  EXPECT_EQ(image.cols, 800);
  EXPECT_EQ(image.rows, 600);
  EXPECT_EQ(image.channels(), 3);
  cv::Scalar mean, sd;
  cv::meanStdDev(image, mean, sd);
  EXPECT_GT(sd[0] + sd[1] + sd[2], 5.0);
}

TEST(PiAgentCli, HelpStatsAndErrors) {
  const CliRun help = RunCli("--help");
  EXPECT_EQ(help.status, 0);
  EXPECT_NE(help.out.find("--server"), std::string::npos);

  const CliRun stats = RunCli("--source sim:width=320,height=240,frames=3 --stats");
  EXPECT_EQ(stats.status, 0) << stats.err;
  const auto j = nlohmann::json::parse(stats.out);
  EXPECT_EQ(j["frames"], 3);

  const CliRun missing = RunCli("--source /nonexistent/video.mp4");
  EXPECT_EQ(missing.status, 1);
  EXPECT_NE(missing.err.find("pi-agent: error: source '/nonexistent/video.mp4': no such file"),
            std::string::npos)
      << missing.err;
  EXPECT_TRUE(missing.out.empty());

  const CliRun no_source = RunCli("--camera left");
  EXPECT_NE(no_source.status, 0);
  EXPECT_NE(no_source.err.find("--source"), std::string::npos);

  // Nothing listens on port 1: connection refused, give up after 1 retry.
  const CliRun unreachable = RunCli(
      "--server ws://127.0.0.1:1 --token t --source sim:width=320,height=240 --connect-timeout 0.5 "
      "--max-retries 1 --log-level off");
  EXPECT_EQ(unreachable.status, 1);
  EXPECT_NE(unreachable.err.find("cannot reach the server"), std::string::npos) << unreachable.err;
  EXPECT_NE(unreachable.err.find("ws://127.0.0.1:1/ws/agent"), std::string::npos)
      << unreachable.err;
}

}  // namespace
}  // namespace station::agent
