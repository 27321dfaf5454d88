# Cross-module and end-to-end tests.
station_add_test(NAME tracking_accuracy_test
  SRCS tracking_accuracy_test.cc demo_data_test.cc
  DEPS station_core station_core_io station_test_support)
