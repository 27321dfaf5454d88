// C-arm positions in a session (docs/sessions.md, "C-arm positions"): how an
// event's view text carries the angles, time per angle band, and target
// views ("a true AP of the hip") scored from the shots. Pure functions, no I/O.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/protocol.h"
#include "core/result.h"

namespace station::server::sessions {

// The view text an event or sample stores: the view id alone (clients
// without angles, sessions recorded before), or "id@orbital,angular" with the
// angles in degrees rounded to 0.1 (e.g. "ap@0,0", "custom@23.5,-4"). Kept in
// the existing text column, so the stores need no new schema.
std::string CarmViewText(const std::string& id, const std::optional<core::CarmAngles>& angles);

struct CarmPosition {
  std::string id;                          // "ap", "custom", ...
  std::optional<core::CarmAngles> angles;  // none: an old client's event
};
// Inverse of CarmViewText; text without a valid "@o,a" suffix is an id.
CarmPosition ParseCarmViewText(std::string_view text);

// Angle between the two positions' beam directions, degrees in [0, 180]
// (ct/carm_geometry.h: d = (sin o cos a, -cos o cos a, sin a)).
double BeamAngleDeg(const core::CarmAngles& a, const core::CarmAngles& b);

// Centre of the band of width `band_deg` holding `angle_deg`; bands are
// centred on multiples of the width, so 0 (AP) is a band's centre.
double BandCentreDeg(double angle_deg, double band_deg);

// A view the instructor asks the trainee to take.
struct TargetView {
  std::string name;  // "true AP of the hip"
  core::CarmAngles angles;
  double tolerance_deg = 5;  // BeamAngleDeg within this = achieved
};

// Parses `[{"name","orbital","angular","tolerance_deg"?}, ...]` (at most 16);
// errors name the entry and field.
core::Result<std::vector<TargetView>> ParseTargetViews(const nlohmann::json& json);
nlohmann::json TargetViewsToJson(std::span<const TargetView> views);

// A fluoro shot with the C-arm position it was taken at.
struct CarmShot {
  int64_t t_us = 0;
  CarmPosition position;
};

struct TargetViewScore {
  TargetView target;
  bool achieved = false;            // a shot within tolerance
  std::optional<double> error_deg;  // at the first shot within tolerance, else the best shot
  int shots = 0;                    // shots it took (achieved), else all shots taken
  std::optional<int64_t> t_us;      // of that shot
  std::optional<core::CarmAngles> shot_angles;
};

// Scores each target over the session's shots in time order: the first shot
// within tolerance (how many shots it took, its error), else the closest shot.
// Shots without angles count as shots but cannot hit a target.
std::vector<TargetViewScore> ScoreTargetViews(std::span<const TargetView> targets,
                                              std::span<const CarmShot> shots);
nlohmann::json TargetViewScoresToJson(std::span<const TargetViewScore> scores);

}  // namespace station::server::sessions
