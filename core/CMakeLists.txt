station_add_library(NAME station_core
  SRCS check.cc rigid_transform.cc
  DEPS Eigen3::Eigen nlohmann_json::nlohmann_json)
