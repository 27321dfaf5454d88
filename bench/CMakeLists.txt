# Benchmarks: plain executables with their own timing (not run by ctest).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/drr_bench.cc AND TARGET station_ct)
  station_add_executable(NAME drr_bench SRCS drr_bench.cc DEPS station_ct CLI11::CLI11)
endif()
