# Cross-module and end-to-end tests.
station_add_test(NAME tracking_accuracy_test
  SRCS tracking_accuracy_test.cc demo_data_test.cc
  DEPS station_core station_core_io station_test_support)

# Browser tests of the web app against the real server and agents
# (tests/e2e, docs/web.md): ctest label "e2e".
if(TARGET station-server AND TARGET pi_agent)
  add_subdirectory(e2e)
endif()
