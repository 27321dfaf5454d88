// Per-marker colour thresholds and blob filters of the segmenter, with their
// JSON codec (agent config file and the server's `config` message).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"

namespace station::agent {

// One marker colour. Hue follows OpenCV's 8-bit HSV convention (0..179,
// degrees / 2); saturation and value are 0..255. A hue range with
// h_min > h_max wraps around 180 (red: [170, 8] means 170..179 and 0..8).
struct MarkerSpec {
  int id = 0;        // tool marker id (protocol `markers[].id`)
  std::string name;  // for logs and the preview ("green")
  int h_min = 0, h_max = 179;
  int s_min = 0, s_max = 255;
  int v_min = 0, v_max = 255;
  // Smaller blobs are noise: under ~3 px radius a blob has too few pixels
  // for its shading and shape to tell a sphere from a speck of a textured
  // room (20 let 5 specks in 48 photographs through as markers; 30: 1).
  double min_area_px = 30.0;
  double max_area_px = 200000.0;   // larger blobs are not a marker
  double min_circularity = 0.92;   // 1 - |blob xor moment ellipse| / area, see segmenter.h
  double min_aspect = 0.7;         // minor / major axis of the moment ellipse
  double max_edge_error_px = 1.0;  // boundary deviation from the moment ellipse, see segmenter.h
  double min_quality = 0.0;        // blob quality (shading, hue spread, shape), see segmenter.h

  bool HueContains(int h) const {
    return h_min <= h_max ? (h >= h_min && h <= h_max) : (h >= h_min || h <= h_max);
  }
  // Whether an 8-bit HSV triple lies inside this marker's range.
  bool Contains(int h, int s, int v) const {
    return HueContains(h) && s >= s_min && s <= s_max && v >= v_min && v <= v_max;
  }
};

// All marker colours the agent looks for. Order matters only where ranges
// overlap: the first matching marker takes the pixel.
struct MarkerConfig {
  std::vector<MarkerSpec> markers;
  // Plausible blobs reported per id. 1: the best one, and none when a
  // second is nearly as big (ambiguous). More (several tools, a calibration
  // frame of same-coloured markers): up to this many, best quality first.
  int max_per_id = 1;

  // Error names the marker and field ("markers[2].h_min: must be 0..179").
  core::Status Validate() const;
  const MarkerSpec* Find(int id) const;
};

// Defaults for the thesis probe: 1 green, 2 yellow, 3 blue, 4 red. The
// thesis' own ranges (Appendix B) overlap heavily (its "yellow" accepts any
// bright pixel), so these are narrower, centred on saturated paint colours
// under the dark background the thesis prescribes (section 4.3).
MarkerConfig DefaultMarkerConfig();

// Parses `{"markers":[{"id":1,"name":"green","h":[45,80],"s":[90,255],
// "v":[50,255],"min_area":30,"max_area":200000,"min_circularity":0.92,
// "min_aspect":0.7,
// "max_edge_error":1.0,"min_quality":0.25}, ...],"max_per_id":1}`. Fields left
// out keep the value from `base` for a marker id present there (so a partial
// update only names what changes), otherwise MarkerSpec's defaults. Markers
// of `base` not named are kept; `markers` may be left out when `max_per_id`
// is given.
// `source` names the input in errors ("agent.json:7: markers[1].h: ...").
core::Result<MarkerConfig> ParseMarkerConfig(std::string_view text, const std::string& source,
                                             const MarkerConfig& base = DefaultMarkerConfig());
// The same from an already parsed object (the server's `config` message);
// errors without a line ("config: markers[0].h: values must be 0..179").
core::Result<MarkerConfig> MarkerConfigFromJson(const nlohmann::json& body,
                                                const std::string& source,
                                                const MarkerConfig& base = DefaultMarkerConfig());
nlohmann::json ToJson(const MarkerConfig& config);

}  // namespace station::agent
