# Benchmarks: plain executables that print tables (not part of ctest).
if(TARGET station_agent AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/segmentation_bench.cc)
  station_add_executable(NAME segmentation_bench SRCS segmentation_bench.cc DEPS station_agent)
endif()
