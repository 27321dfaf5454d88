# Benchmarks: plain executables, not part of ctest.

# station-server: latency, ingestion and accuracy against the noise floor.
if(TARGET station_server AND TARGET station_ws_test_client)
  station_add_executable(NAME server_bench SRCS server_bench.cc
    DEPS station_server station_server_test_rig station_ws_test_client CLI11::CLI11)
endif()
