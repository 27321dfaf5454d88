// A throw-away PostgreSQL server for tests and benchmarks: `initdb` and
// `pg_ctl` (Debian's /usr/lib/postgresql/*/bin) in a temporary folder, on a
// free loopback port, as user `nobody` when running as root (PostgreSQL
// refuses to run as root, and CI runs as root). Stopped and removed when
// destroyed.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/result.h"

namespace station::server::sessions::testing {

struct PgTestClusterOptions {
  // false: fsync off, for fast tests; true: the defaults of a real server
  // (each commit reaches the disk), for benchmarks.
  bool durable = false;
};

class PgTestCluster {
 public:
  // The newest installed PostgreSQL's bin folder, or "" when there is none.
  static std::filesystem::path FindBinDir();
  // Creates and starts a cluster; an error says which step failed (with the
  // server log's tail).
  static core::Result<std::unique_ptr<PgTestCluster>> Start(PgTestClusterOptions options = {});
  ~PgTestCluster();
  PgTestCluster(const PgTestCluster&) = delete;
  PgTestCluster& operator=(const PgTestCluster&) = delete;

  // A new empty database; returns its postgresql:// URL.
  core::Result<std::string> CreateDatabase();
  std::string Url(const std::string& database) const;
  int port() const { return port_; }

  // Stops the server (fast shutdown: clients are cut off) and starts it
  // again on the same port, as in a database restart during a recording.
  core::Status Stop();
  core::Status Restart();

 private:
  PgTestCluster(std::filesystem::path bin, std::filesystem::path dir, int port,
                PgTestClusterOptions options);
  // Runs a PostgreSQL tool (as nobody when root); its output goes to the log.
  core::Status RunTool(const std::string& tool, std::vector<std::string> args) const;
  core::Status StartServer();
  std::string LogTail() const;

  const std::filesystem::path bin_, dir_;
  const int port_;
  const PgTestClusterOptions options_;
  bool running_ = false;
  int databases_ = 0;
};

}  // namespace station::server::sessions::testing
