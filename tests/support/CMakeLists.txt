# Shared test support: the synthetic rig, matchers and temp folders (used by
# every module's tests and the benchmarks).
station_add_library(NAME station_test_support
  SRCS synthetic_rig.cc temp_dir.cc
  DEPS station_core GTest::gmock)

add_executable(write_demo_rig write_demo_rig.cc)
target_link_libraries(write_demo_rig PRIVATE station_test_support station_core_io)
station_apply_options(write_demo_rig)
