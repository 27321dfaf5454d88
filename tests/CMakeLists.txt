# Cross-module integration and end-to-end tests, and their support code.
station_add_test(NAME tracking_accuracy_test
  SRCS tracking_accuracy_test.cc demo_data_test.cc
  DEPS station_core station_core_io station_test_support)

# Loopback WebSocket/HTTP client for the server's end-to-end tests and bench.
if(TARGET station_server AND NOT TARGET station_ws_test_client)
  station_add_library(NAME station_ws_test_client SRCS support/ws_client.cc
    DEPS Boost::headers Threads::Threads)
  target_compile_definitions(station_ws_test_client PUBLIC BOOST_ASIO_NO_DEPRECATED)
  station_add_test(NAME e2e_tracking_test SRCS e2e_tracking_test.cc
    DEPS station_server station_test_support station_ws_test_client nlohmann_json::nlohmann_json
    TIMEOUT 60)
  # What browsers may do to a running station: view ids, rates, redaction,
  # previews, the render queue (issue 15).
  station_add_test(NAME live_limits_test SRCS live_limits_test.cc
    DEPS station_server station_test_support station_ws_test_client nlohmann_json::nlohmann_json
    TIMEOUT 60)
  # The OpenIGTLink stream against /ws/live (issue 16).
  if(TARGET station_server_igtl)
    station_add_test(NAME igtl_e2e_test SRCS igtl_e2e_test.cc
      DEPS station_server_igtl station_test_support station_ws_test_client TIMEOUT 60)
  endif()
  # The transport on raw sockets: limits, floods, Origin/Host, deadlines (issue 15).
  station_add_test(NAME transport_test SRCS transport_test.cc
    DEPS station_server Boost::headers TIMEOUT 60)
  # HTTPS and WSS with the real agent: pinned, CA file, wrong pin (issue 15).
  if(TARGET station_agent)
    station_add_test(NAME tls_test SRCS tls_test.cc
      DEPS station_server station_server_app station_agent nlohmann_json::nlohmann_json
      TIMEOUT 60)
  endif()
  # Colour tuning across the real agent and server (issue 14).
  if(TARGET station_agent)
    station_add_test(NAME agent_config_test SRCS agent_config_test.cc
      DEPS station_server station_agent station_ws_test_client nlohmann_json::nlohmann_json
      TIMEOUT 60)
  endif()
endif()

# Browser tests of the web app against the real server and agents
# (tests/e2e, docs/web.md): ctest label "e2e".
if(TARGET station-server AND TARGET pi_agent)
  add_subdirectory(e2e)
endif()

# Tracking with a deliberately imperfect calibration (issue 13): the pose
# gates follow the calibration in force.
if(TARGET station_calib AND TARGET station_server_tracking)
  station_add_test(NAME imperfect_calibration_test SRCS imperfect_calibration_test.cc
    DEPS station_server_tracking station_calib station_test_support)
endif()
