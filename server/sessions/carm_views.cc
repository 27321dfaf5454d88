// C-arm positions: view text codec, beam angles, bands, target-view scoring.
#include "server/sessions/carm_views.h"

#include <Eigen/Core>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <numbers>

namespace station::server::sessions {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr size_t kMaxTargetViews = 16;
constexpr size_t kMaxTargetNameChars = 128;

// Shortest text of an angle rounded to 0.1 degree (the server's render step).
std::string AngleText(double deg) {
  double rounded = std::round(deg * 10.0) / 10.0;
  if (rounded == 0) rounded = 0;  // no "-0"
  char buf[32];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, rounded);
  return ec == std::errc() ? std::string(buf, end) : std::to_string(rounded);
}

std::optional<double> ParseNumber(std::string_view text) {
  double v = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || end != text.data() + text.size() || !std::isfinite(v))
    return std::nullopt;
  return v;
}

Eigen::Vector3d BeamDirection(const core::CarmAngles& a) {
  const double o = a.orbital_deg * kDeg, g = a.angular_deg * kDeg;
  return {std::sin(o) * std::cos(g), -std::cos(o) * std::cos(g), std::sin(g)};
}

// One target's entry, or the error naming it.
core::Result<TargetView> ParseTargetView(const nlohmann::json& item, size_t index) {
  const std::string where = "target_views[" + std::to_string(index) + "]";
  if (!item.is_object()) return core::Fail(where + ": must be an object");
  const auto name = item.find("name");
  if (name == item.end() || !name->is_string() || name->get<std::string>().empty() ||
      name->get<std::string>().size() > kMaxTargetNameChars) {
    return core::Fail(where + ".name: must be a string of 1 to " +
                      std::to_string(kMaxTargetNameChars) + " characters");
  }
  TargetView view{name->get<std::string>(), {}, 5.0};
  for (const auto& [key, limit, out] : {std::tuple{"orbital", 180.0, &view.angles.orbital_deg},
                                        std::tuple{"angular", 90.0, &view.angles.angular_deg}}) {
    const auto it = item.find(key);
    if (it == item.end() || !it->is_number() || !(std::abs(it->get<double>()) <= limit)) {
      return core::Fail(where + "." + key + ": must be a number in [-" + AngleText(limit) + ", " +
                        AngleText(limit) + "] degrees");
    }
    *out = it->get<double>();
  }
  if (const auto it = item.find("tolerance_deg"); it != item.end()) {
    if (!it->is_number() || !(it->get<double>() > 0 && it->get<double>() <= 45)) {
      return core::Fail(where + ".tolerance_deg: must be a number in (0, 45] degrees");
    }
    view.tolerance_deg = it->get<double>();
  }
  return view;
}

nlohmann::json AnglesJson(const core::CarmAngles& a) {
  return {{"orbital", a.orbital_deg}, {"angular", a.angular_deg}};
}

}  // namespace

std::string CarmViewText(const std::string& id, const std::optional<core::CarmAngles>& angles) {
  if (!angles) return id;
  return id + "@" + AngleText(angles->orbital_deg) + "," + AngleText(angles->angular_deg);
}

CarmPosition ParseCarmViewText(std::string_view text) {
  const size_t at = text.rfind('@');
  if (at == std::string_view::npos) return {std::string(text), std::nullopt};
  const std::string_view rest = text.substr(at + 1);
  const size_t comma = rest.find(',');
  if (comma == std::string_view::npos) return {std::string(text), std::nullopt};
  const auto orbital = ParseNumber(rest.substr(0, comma));
  const auto angular = ParseNumber(rest.substr(comma + 1));
  if (!orbital || !angular) return {std::string(text), std::nullopt};
  return {std::string(text.substr(0, at)), core::CarmAngles{*orbital, *angular}};
}

double BeamAngleDeg(const core::CarmAngles& a, const core::CarmAngles& b) {
  // atan2 of |cross| and dot: accurate near 0, where acos is not.
  const Eigen::Vector3d da = BeamDirection(a), db = BeamDirection(b);
  return std::atan2(da.cross(db).norm(), da.dot(db)) / kDeg;
}

double BandCentreDeg(double angle_deg, double band_deg) {
  const double centre = std::round(angle_deg / band_deg) * band_deg;
  return centre == 0 ? 0.0 : centre;
}

core::Result<std::vector<TargetView>> ParseTargetViews(const nlohmann::json& json) {
  if (!json.is_array()) return core::Fail("target_views: must be an array");
  if (json.size() > kMaxTargetViews) {
    return core::Fail("target_views: at most " + std::to_string(kMaxTargetViews) + " targets");
  }
  std::vector<TargetView> views;
  for (size_t i = 0; i < json.size(); ++i) {
    auto view = ParseTargetView(json[i], i);
    if (!view.ok()) return view.error();
    views.push_back(std::move(view).value());
  }
  return views;
}

nlohmann::json TargetViewsToJson(std::span<const TargetView> views) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& v : views) {
    out.push_back({{"name", v.name},
                   {"orbital", v.angles.orbital_deg},
                   {"angular", v.angles.angular_deg},
                   {"tolerance_deg", v.tolerance_deg}});
  }
  return out;
}

std::vector<TargetViewScore> ScoreTargetViews(std::span<const TargetView> targets,
                                              std::span<const CarmShot> shots) {
  std::vector<TargetViewScore> scores;
  for (const TargetView& target : targets) {
    TargetViewScore score{target, false, std::nullopt, 0, std::nullopt, std::nullopt};
    int n = 0;
    for (const CarmShot& shot : shots) {
      ++n;
      if (!shot.position.angles) continue;
      const double error = BeamAngleDeg(*shot.position.angles, target.angles);
      if (!score.error_deg || error < *score.error_deg) {
        score.error_deg = error;
        score.t_us = shot.t_us;
        score.shot_angles = shot.position.angles;
      }
      if (error <= target.tolerance_deg) {
        score.achieved = true;  // the first hit counts, even if a later shot is closer
        break;
      }
    }
    score.shots = n;
    scores.push_back(std::move(score));
  }
  return scores;
}

nlohmann::json TargetViewScoresToJson(std::span<const TargetViewScore> scores) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& s : scores) {
    nlohmann::json j = TargetViewsToJson(std::span(&s.target, 1))[0];
    j["achieved"] = s.achieved;
    j["error_deg"] = s.error_deg ? nlohmann::json(*s.error_deg) : nlohmann::json(nullptr);
    j["shots"] = s.shots;
    j["t_us"] = s.t_us ? nlohmann::json(*s.t_us) : nlohmann::json(nullptr);
    j["shot"] = s.shot_angles ? AnglesJson(*s.shot_angles) : nlohmann::json(nullptr);
    out.push_back(std::move(j));
  }
  return out;
}

}  // namespace station::server::sessions
