// Static file serving with path checks.
#include "server/net/static_files.h"

#include <fstream>
#include <map>
#include <sstream>

namespace station::server::net {

StaticFiles::StaticFiles(std::filesystem::path root) {
  std::error_code ec;
  if (!root.empty()) {
    auto canonical = std::filesystem::weakly_canonical(root, ec);
    root_ = ec ? root : canonical;
  }
}

std::string StaticFiles::ContentType(const std::filesystem::path& file) {
  static const std::map<std::string, std::string> kTypes = {
      {".html", "text/html; charset=utf-8"},
      {".js", "text/javascript; charset=utf-8"},
      {".mjs", "text/javascript; charset=utf-8"},
      {".css", "text/css; charset=utf-8"},
      {".json", "application/json"},
      {".svg", "image/svg+xml"},
      {".png", "image/png"},
      {".jpg", "image/jpeg"},
      {".jpeg", "image/jpeg"},
      {".ico", "image/x-icon"},
      {".woff2", "font/woff2"},
      {".txt", "text/plain; charset=utf-8"},
      {".map", "application/json"}};
  auto it = kTypes.find(file.extension().string());
  return it == kTypes.end() ? "application/octet-stream" : it->second;
}

std::optional<HttpResponse> StaticFiles::Serve(const std::string& path) const {
  if (root_.empty() || path.empty() || path.front() != '/') return std::nullopt;
  std::string relative;
  if (path == "/") {
    relative = "index.html";
  } else if (path == "/dashboard" || path == "/dashboard/") {
    relative = "dashboard.html";
  } else {
    relative = path.substr(1);
  }
  if (relative.find('\\') != std::string::npos || relative.find('\0') != std::string::npos) {
    return std::nullopt;
  }
  // Segment checks before touching the file system: no "..", no hidden files.
  std::stringstream segments(relative);
  for (std::string seg; std::getline(segments, seg, '/');) {
    if (seg.empty() || seg.front() == '.') return std::nullopt;
  }
  std::filesystem::path file = root_ / relative;
  std::error_code ec;
  // Symbolic links out of the folder are refused too.
  const auto canonical = std::filesystem::weakly_canonical(file, ec);
  if (ec) return std::nullopt;
  const std::string root_str = root_.string() + "/";
  if (canonical.string().rfind(root_str, 0) != 0) return std::nullopt;
  if (std::filesystem::is_directory(canonical, ec)) return std::nullopt;
  std::ifstream in(canonical, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream body;
  body << in.rdbuf();
  HttpResponse r;
  r.status = 200;
  r.content_type = ContentType(canonical);
  r.body = body.str();
  r.headers.emplace_back("Cache-Control", "no-cache");
  return r;
}

}  // namespace station::server::net
