// The bundled demo station compiled in, so an installed binary with no data
// files still starts: two simulated 1920x1080 cameras "left" and "right" 60
// degrees apart, 900 mm from a workspace centred at (270, -20, 30) mm, looking
// down 35 degrees (the geometry of tests/support/server_rig.h).
#include "server/app/demo_data.h"

namespace station::server {

std::string_view DemoCalibrationJson() {
  static constexpr std::string_view kJson =
      "{\"units\":\"mm\",\"cameras\":[{\"name\":\"left\",\"width\":1920,\"height\":1080,\"K\":[["
      "1450.0,0,959.5],["
      "0,1450.0,539.5],[0,0,1]],\"dist\":[-0.12,0.05,0.0005,-0.0003,0.0],\"R\":[[0.866025403784,-0."
      "5,"
      "0.0],[-0.286788218176,-0.496731764892,-0.819152044289],[0.409576022144,0.709406479916,-0.5"
      "73576436351]],\"t\":[-243.826859022,92.072744938,820.80989671],\"rms_px\":0.25},{\"name\":"
      "\"right"
      "\",\"width\":1920,\"height\":1080,\"K\":[[1450.0,0,959.5],[0,1450.0,539.5],[0,0,1]],"
      "\"dist\":[-0.12"
      ",0.05,0.0005,-0.0003,0.0],\"R\":[[0.866025403784,0.5,-0.0],[0.286788218176,-0.496731764892,-"
      "0.819152044289],[-0.409576022144,0.709406479916,-0.573576436351]],\"t\":[-223.826859022,-62."
      "792892877,1041.980948668],\"rms_px\":0.25}]}";
  return kJson;
}

}  // namespace station::server
