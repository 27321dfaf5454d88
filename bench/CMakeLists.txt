# Benchmarks: plain executables that print tables; never part of ctest.
if(NOT STATION_BUILD_BENCH)
  return()
endif()

station_add_executable(NAME thesis_pipeline_bench SRCS thesis_pipeline_bench.cc
  DEPS station_core station_test_support)
