# station_server_igtl: the OpenIGTLink server for 3D Slicer (issue 16), on
# Debian's OpenIGTLink library (libopenigtlink-dev) and Boost.Asio.
station_add_library(NAME station_server_igtl
  SRCS igtl_messages.cc igtl_server.cc station_link.cc
  DEPS station_server station_core station::openigtlink Boost::headers spdlog::spdlog
       Threads::Threads)
target_compile_definitions(station_server_igtl PUBLIC BOOST_ASIO_NO_DEPRECATED)

station_add_test(NAME server_igtl_test
  SRCS igtl_messages_test.cc igtl_server_test.cc
  DEPS station_server_igtl station_test_support)
