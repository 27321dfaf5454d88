// Tests of the REST router, target parsing, error mapping and view routes.
#include "server/net/router.h"

#include <gtest/gtest.h>

#include "server/net/server_context.h"
#include "server/view_provider.h"

namespace station::server::net {
namespace {

HttpRequest Get(const std::string& target, const std::string& method = "GET") {
  HttpRequest r;
  r.method = method;
  r.target = target;
  EXPECT_TRUE(ParseTarget(target, &r.path, &r.query)) << target;
  return r;
}

TEST(ParseTarget, SplitsAndDecodesPathAndQuery) {
  std::string path;
  std::map<std::string, std::string> query;
  ASSERT_TRUE(ParseTarget("/a%20b/c?x=1&name=J%C3%BCrg+en&flag", &path, &query));
  EXPECT_EQ(path, "/a b/c");
  EXPECT_EQ(query.at("x"), "1");
  EXPECT_EQ(query.at("name"), "J\xC3\xBCrg en");
  EXPECT_EQ(query.at("flag"), "");
  EXPECT_FALSE(ParseTarget("relative", &path, &query));
  EXPECT_FALSE(ParseTarget("/bad%zz", &path, &query));
  EXPECT_FALSE(ParseTarget("/trunc%4", &path, &query));
  EXPECT_FALSE(ParseTarget("/nul%00", &path, &query));
}

TEST(Router, MatchesPatternsAndMapsErrors) {
  Router router;
  router.Add("GET", "/api/health", [](const HttpRequest&) {
    return JsonResponse({{"status", "ok"}});
  });
  router.Add("POST", "/api/sessions/{id}/start", [](const HttpRequest& r) {
    return JsonResponse({{"id", r.params.at("id")}});
  });
  router.Add("GET", "/boom",
             [](const HttpRequest&) -> HttpResponse { throw std::runtime_error("bug"); });

  auto ok = router.Handle(Get("/api/health"));
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  EXPECT_EQ(ok->body, R"({"status":"ok"})");
  auto param = router.Handle(Get("/api/sessions/42/start", "POST"));
  ASSERT_TRUE(param);
  EXPECT_EQ(param->body, R"({"id":"42"})");
  auto wrong_method = router.Handle(Get("/api/sessions/42/start"));
  ASSERT_TRUE(wrong_method);
  EXPECT_EQ(wrong_method->status, 405);
  EXPECT_NE(wrong_method->body.find("\"error\""), std::string::npos);
  EXPECT_FALSE(router.Handle(Get("/api/sessions//start", "POST")));  // empty id: no route
  EXPECT_FALSE(router.Handle(Get("/index.html")));
  auto boom = router.Handle(Get("/boom"));
  ASSERT_TRUE(boom);
  EXPECT_EQ(boom->status, 500);
  EXPECT_EQ(boom->body, R"({"error":"internal error"})");
  auto head = router.Find("HEAD", "/api/health");
  EXPECT_NE(head.handler, nullptr);
  EXPECT_THROW(router.Add("GET", "/api/health", [](const HttpRequest&) { return HttpResponse{}; }),
               core::CheckFailure);
}

TEST(ErrorResponse, EscapesTheMessage) {
  auto r = ErrorResponse(400, "bad \"name\"\n\xff");
  EXPECT_EQ(r.status, 400);
  auto j = nlohmann::json::parse(r.body);
  EXPECT_EQ(j.at("error").get<std::string>().substr(0, 11), "bad \"name\"\n");
}

TEST(ErrorResponse, MapsEachCodeToItsStatus) {
  EXPECT_EQ(StatusFor(core::ErrorCode::kInvalidArgument), 400);
  EXPECT_EQ(StatusFor(core::ErrorCode::kUnauthenticated), 401);
  EXPECT_EQ(StatusFor(core::ErrorCode::kNotFound), 404);
  EXPECT_EQ(StatusFor(core::ErrorCode::kConflict), 409);
  EXPECT_EQ(StatusFor(core::ErrorCode::kInternal), 500);
  EXPECT_EQ(StatusFor(core::ErrorCode::kUnavailable), 503);
  auto conflict = ErrorResponse(core::Conflict("busy"));
  EXPECT_EQ(conflict.status, 409);
  EXPECT_EQ(conflict.body, R"({"error":"busy"})");
  EXPECT_TRUE(conflict.headers.empty());
  auto unauthenticated = ErrorResponse(core::Unauthenticated("log in"));
  EXPECT_EQ(unauthenticated.status, 401);
  ASSERT_EQ(unauthenticated.headers.size(), 1u);
  EXPECT_EQ(unauthenticated.headers[0].first, "WWW-Authenticate");
  EXPECT_EQ(unauthenticated.headers[0].second, "Bearer");
}

TEST(BearerToken, ParsesTheHeader) {
  HttpRequest r;
  EXPECT_EQ(BearerToken(r), "");
  r.headers["authorization"] = "Bearer abc";
  EXPECT_EQ(BearerToken(r), "abc");
  r.headers["authorization"] = "bearer   abc  ";
  EXPECT_EQ(BearerToken(r), "abc");
  r.headers["authorization"] = "BEARER\tabc";
  EXPECT_EQ(BearerToken(r), "");  // the scheme ends with a space
  r.headers["authorization"] = "Basic abc";
  EXPECT_EQ(BearerToken(r), "");
  r.headers["authorization"] = "Bearer ";
  EXPECT_EQ(BearerToken(r), "");
}

TEST(Tokens, ComparesAndExtracts) {
  EXPECT_TRUE(TokenMatches("secret-token", "secret-token"));
  EXPECT_FALSE(TokenMatches("secret-token", "secret-tokeN"));
  EXPECT_FALSE(TokenMatches("secret-token", "secret"));
  EXPECT_FALSE(TokenMatches("", ""));
  HttpRequest r = Get("/ws/agent?token=abc%2B1");
  EXPECT_EQ(PresentedToken(r), "abc+1");
  r.headers["authorization"] = "Bearer xyz";
  EXPECT_EQ(PresentedToken(r), "xyz");
  r.headers["authorization"] = "bearer  xyz ";  // the one Bearer rule
  EXPECT_EQ(PresentedToken(r), "xyz");
  r.headers["authorization"] = "Basic xyz";
  EXPECT_EQ(PresentedToken(r), "abc+1");
  r.headers["authorization"] = "Bearer ";
  EXPECT_EQ(PresentedToken(r), "abc+1");
}

class FakeViews : public ViewProvider {
 public:
  std::vector<ViewInfo> Views() const override {
    // Filled in place: copying a local out of an initializer list trips
    // g++ 12's -Wmaybe-uninitialized on the short label string.
    std::vector<ViewInfo> views(1);
    ViewInfo& v = views[0];
    v.id = "ap";
    v.label = "AP";
    v.width = 512;
    v.height = 512;
    v.P << 1, 0, 0, 10, 0, 1, 0, 20, 0, 0, 0, 1;
    return views;
  }
  core::Result<std::string> ViewImageJpeg(const std::string& id) const override {
    if (id != "ap") return core::Fail("no view '" + id + "'");
    return std::string("\xff\xd8jpeg");
  }
  core::Result<std::string> RenderJpeg(double orbital, double angular) const override {
    return "render " + std::to_string(static_cast<int>(orbital)) + " " +
           std::to_string(static_cast<int>(angular));
  }
};

TEST(RegisterViewRoutes, ServesViewsImagesAndRenders) {
  Router router;
  RegisterViewRoutes(router, std::make_shared<FakeViews>());
  auto views = router.Handle(Get("/api/views"));
  ASSERT_TRUE(views);
  auto j = nlohmann::json::parse(views->body);
  ASSERT_EQ(j.size(), 1u);
  EXPECT_EQ(j[0]["id"], "ap");
  EXPECT_EQ(j[0]["P"][1][3], 20.0);
  EXPECT_EQ(j[0]["angles"]["orbital"], 0.0);
  auto image = router.Handle(Get("/api/views/ap/image.jpg"));
  ASSERT_TRUE(image);
  EXPECT_EQ(image->content_type, "image/jpeg");
  EXPECT_EQ(router.Handle(Get("/api/views/lat/image.jpg"))->status, 404);
  EXPECT_TRUE(router.Find("GET", "/api/views/render.jpg").options.blocking);
  EXPECT_EQ(router.Handle(Get("/api/views/render.jpg?orbital=30&angular=-10"))->body,
            "render 30 -10");
  EXPECT_EQ(router.Handle(Get("/api/views/render.jpg?orbital=abc"))->status, 400);
  EXPECT_EQ(router.Handle(Get("/api/views/render.jpg?orbital=400"))->status, 400);
}

}  // namespace
}  // namespace station::server::net
