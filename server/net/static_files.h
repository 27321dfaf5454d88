// Serves the web app from its folder: `/` is index.html, `/dashboard` is
// dashboard.html, other paths map into the folder with no way out of it.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include "server/net/http_types.h"

namespace station::server::net {

class StaticFiles {
 public:
  // An empty root serves nothing (every path is 404).
  explicit StaticFiles(std::filesystem::path root);

  // The file for a decoded request path; nullopt when there is none. Paths
  // with "..", backslashes, NUL or hidden segments are refused.
  std::optional<HttpResponse> Serve(const std::string& path) const;
  const std::filesystem::path& root() const { return root_; }

  static std::string ContentType(const std::filesystem::path& file);

 private:
  std::filesystem::path root_;
};

}  // namespace station::server::net
