# station_core: pure geometry and protocol code (no I/O, threads or clocks).
station_add_library(NAME station_core
  SRCS check.cc rigid_transform.cc camera.cc dlt.cc triangulation.cc rigid_fit.cc
       registration.cc json_doc.cc files.cc protocol.cc
  DEPS Eigen3::Eigen nlohmann_json::nlohmann_json)

# station_core_io: file reading and atomic writing, at the edge of the core.
station_add_library(NAME station_core_io SRCS io/file_io.cc DEPS station_core)

# One-Euro jitter filter for the tracked pose (its own test binary so it merges
# independently of the other core tests).
target_sources(station_core PRIVATE one_euro_filter.cc)
station_add_test(NAME core_one_euro_filter_test SRCS one_euro_filter_test.cc DEPS station_core)
