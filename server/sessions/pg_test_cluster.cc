// PgTestCluster: the temporary folder, the tools run as `nobody`, the port.
#include "server/sessions/pg_test_cluster.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <vector>

#include "server/sessions/pg_connection.h"

namespace station::server::sessions::testing {
namespace {

// A port the kernel just handed out on 127.0.0.1 (free at this moment).
int FreeLoopbackPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof addr;
  int port = 0;
  if (fd >= 0 && ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  if (fd >= 0) ::close(fd);
  return port;
}

// fork + exec of argv, stdout/stderr appended to `log`; the exit status.
int Spawn(const std::vector<std::string>& argv, const std::filesystem::path& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    FILE* out = std::fopen(log.c_str(), "a");
    if (out) {
      ::dup2(fileno(out), STDOUT_FILENO);
      ::dup2(fileno(out), STDERR_FILENO);
    }
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execvp(args[0], args.data());
    ::_exit(127);
  }
  int status = 0;
  if (pid < 0 || ::waitpid(pid, &status, 0) < 0) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace

std::filesystem::path PgTestCluster::FindBinDir() {
  std::vector<std::filesystem::path> found;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator("/usr/lib/postgresql", ec)) {
    const auto bin = entry.path() / "bin";
    if (std::filesystem::exists(bin / "initdb") && std::filesystem::exists(bin / "pg_ctl")) {
      found.push_back(bin);
    }
  }
  if (found.empty()) return {};
  // Versions are folder names ("15", "16"): the highest number wins.
  return *std::max_element(found.begin(), found.end(), [](const auto& a, const auto& b) {
    return std::stoi(a.parent_path().filename().string()) <
           std::stoi(b.parent_path().filename().string());
  });
}

PgTestCluster::PgTestCluster(std::filesystem::path bin, std::filesystem::path dir, int port,
                             PgTestClusterOptions options)
    : bin_(std::move(bin)), dir_(std::move(dir)), port_(port), options_(options) {}

core::Result<std::unique_ptr<PgTestCluster>> PgTestCluster::Start(PgTestClusterOptions options) {
  const auto bin = FindBinDir();
  if (bin.empty()) {
    return core::Fail(
        "no PostgreSQL server binaries under /usr/lib/postgresql/*/bin "
        "(Debian package 'postgresql'; scripts/install-deps installs it)");
  }
  std::string pattern = (std::filesystem::temp_directory_path() / "station_pg_XXXXXX").string();
  if (::mkdtemp(pattern.data()) == nullptr) return core::Fail("cannot create a temporary folder");
  const std::filesystem::path dir = pattern;
  if (::geteuid() == 0) {
    // The server's files belong to the user it runs as.
    const passwd* nobody = ::getpwnam("nobody");
    if (nobody == nullptr || ::chown(dir.c_str(), nobody->pw_uid, nobody->pw_gid) != 0) {
      return core::Fail("running as root, but cannot hand " + dir.string() + " to user nobody");
    }
  }
  const int port = FreeLoopbackPort();
  if (port == 0) return core::Fail("no free loopback port");
  std::unique_ptr<PgTestCluster> cluster(new PgTestCluster(bin, dir, port, options));
  STATION_RETURN_IF_ERROR(
      (cluster->RunTool("initdb", {"-D", (dir / "data").string(), "-U", "station", "--auth=trust",
                                   "-E", "UTF8", "--no-sync", "--no-instructions"})));
  STATION_RETURN_IF_ERROR(cluster->StartServer());
  return cluster;
}

PgTestCluster::~PgTestCluster() {
  if (running_) (void)Stop();
  std::error_code ec;
  std::filesystem::remove_all(dir_, ec);
}

core::Status PgTestCluster::RunTool(const std::string& tool, std::vector<std::string> args) const {
  std::vector<std::string> argv;
  if (::geteuid() == 0) {
    argv = {"setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups", "--"};
  }
  argv.push_back((bin_ / tool).string());
  argv.insert(argv.end(), args.begin(), args.end());
  const auto log = dir_ / "tools.log";
  if (const int rc = Spawn(argv, log); rc != 0) {
    return core::Fail(tool + " failed (exit " + std::to_string(rc) + "): " + LogTail());
  }
  return core::OkStatus();
}

core::Status PgTestCluster::StartServer() {
  std::string server_options = "-p " + std::to_string(port_) + " -k " + dir_.string() +
                               " -c listen_addresses=127.0.0.1 -c max_connections=200";
  if (!options_.durable) server_options += " -c fsync=off -c synchronous_commit=off";
  STATION_RETURN_IF_ERROR(
      (RunTool("pg_ctl", {"-D", (dir_ / "data").string(), "-l", (dir_ / "server.log").string(),
                          "-w", "-t", "60", "-o", server_options, "start"})));
  running_ = true;
  return core::OkStatus();
}

core::Status PgTestCluster::Stop() {
  STATION_RETURN_IF_ERROR(
      (RunTool("pg_ctl", {"-D", (dir_ / "data").string(), "-m", "fast", "-w", "stop"})));
  running_ = false;
  return core::OkStatus();
}

core::Status PgTestCluster::Restart() {
  if (running_) STATION_RETURN_IF_ERROR(Stop());
  return StartServer();
}

std::string PgTestCluster::Url(const std::string& database) const {
  return "postgresql://station@127.0.0.1:" + std::to_string(port_) + "/" + database;
}

core::Result<std::string> PgTestCluster::CreateDatabase() {
  auto admin = PgConnection::Connect(Url("postgres"), 10);
  if (!admin.ok()) return admin.error();
  const std::string name = "t" + std::to_string(::getpid()) + "_" + std::to_string(databases_++);
  // CREATE DATABASE takes no parameters; the name is our own.
  STATION_RETURN_IF_ERROR((*admin)->Exec("CREATE DATABASE " + name));
  return Url(name);
}

std::string PgTestCluster::LogTail() const {
  std::string text;
  for (const char* name : {"tools.log", "server.log"}) {
    std::ifstream in(dir_ / name);
    std::stringstream all;
    all << in.rdbuf();
    text += all.str();
  }
  if (text.size() > 1500) text = "..." + text.substr(text.size() - 1500);
  return text;
}

}  // namespace station::server::sessions::testing
