// REST routing: a small table of method + path pattern -> handler. Patterns
// name parameters in braces ("/api/sessions/{id}/start"). Unknown paths give
// 404, a known path with another method 405, a handler that throws 500; all
// through ErrorResponse.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "server/net/http_types.h"

namespace station::server::net {

using RouteHandler = std::function<HttpResponse(const HttpRequest&)>;

struct RouteOptions {
  // The handler does heavy work (e.g. a DRR render): the HTTP session runs it
  // on the worker pool instead of an I/O thread.
  bool blocking = false;
  // Heavier still (renders): the handler runs through this bounded queue
  // instead of the worker pool. It calls the task with true on its own
  // thread, or at once with false when full: the answer is then 429.
  std::function<void(std::function<void(bool accepted)>)> queue;
};

// Add routes before the server starts; lookups are then read-only and
// thread-safe.
class Router {
 public:
  // Precondition: pattern starts with '/'; a (method, pattern) pair once.
  void Add(std::string method, std::string pattern, RouteHandler handler,
           RouteOptions options = {});

  struct Match {
    const RouteHandler* handler = nullptr;  // null: no route for this method
    RouteOptions options;
    std::map<std::string, std::string> params;
    bool path_known = false;  // some route has this path (405 rather than 404)
  };
  Match Find(const std::string& method, const std::string& path) const;

  // Finds and runs the handler, mapping failures: 404, 405, 500 (logged).
  // Returns nullopt when no route knows the path (the caller may serve a file).
  std::optional<HttpResponse> Handle(HttpRequest request) const;
  // Runs a matched handler with the 500 mapping.
  static HttpResponse Run(const RouteHandler& handler, const HttpRequest& request);

 private:
  struct Route {
    std::string method;
    std::vector<std::string> segments;  // "{name}" segments are parameters
    RouteHandler handler;
    RouteOptions options;
  };
  std::vector<Route> routes_;
};

}  // namespace station::server::net
