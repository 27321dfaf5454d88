# Shared test support: synthetic rig and matchers (used by every module's tests).
station_add_library(NAME station_test_support
  SRCS synthetic_rig.cc
  DEPS station_core GTest::gmock)
