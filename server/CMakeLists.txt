# One library per folder: station_server_tracking, station_server_net,
# station_server (the root files), station_server_views,
# station_server_sessions, station_server_registration, station_server_setup,
# station_server_app;
# station-server (app/main.cc) is the executable.

# Tracking: pure-ish numerical code and its thread, no networking.
station_add_library(NAME station_server_tracking
  SRCS tracking/synchroniser.cc tracking/pose_estimator.cc tracking/tracking_pipeline.cc
  DEPS station_core station_core_io spdlog::spdlog Threads::Threads)
# Pose gates from the calibration in force (issue 13), with the tracking library.
target_sources(station_server_tracking PRIVATE tracking/pose_gates.cc)
# The drift watch the pipeline feeds, and the tap that hands its frame sets
# to a re-solve job.
target_sources(station_server_tracking PRIVATE tracking/drift_watch.cc tracking/frame_set_tap.cc)
# Several tools sharing colour classes (issue 18).
target_sources(station_server_tracking PRIVATE tracking/multi_tool_estimator.cc)
# The one-camera re-solve: needs calib (EstimateCameraPose), which the
# sanitizer build skips, so it is a library of its own.
if(TARGET station_calib)
  station_add_library(NAME station_server_drift SRCS tracking/camera_resolve.cc
    tracking/camera_resolve_pair.cc
    DEPS station_server_tracking station_calib)
endif()

# Network layer (station::server::net): connections, routing, hub, counters
# and the /metrics text. Beast TUs are few and heavy; everything Beast-free
# (routes, hub, metrics, files) compiles on its own.
station_add_library(NAME station_server_net
  SRCS net/metrics.cc net/camera_registry.cc net/router.cc net/static_files.cc net/hub.cc
       net/server_context.cc net/http_session.cc net/websocket_session.cc net/agent_session.cc
       net/live_session.cc net/agent_configs.cc net/token_bucket.cc net/url_signer.cc
       net/bounded_queue.cc
  DEPS station_server_tracking station_core Boost::headers spdlog::spdlog Threads::Threads
       PkgConfig::SODIUM)
# Transport hardening (issue 15): TLS, the listener's caps, the header checks.
target_sources(station_server_net PRIVATE net/listener.cc net/connection_limiter.cc
  net/request_checks.cc net/tls_context.cc)
target_link_libraries(station_server_net PUBLIC OpenSSL::SSL OpenSSL::Crypto)
# Asio without its deprecated parts (Boost headers are system includes).
target_compile_definitions(station_server_net PUBLIC BOOST_ASIO_NO_DEPRECATED)

# The server itself (station::server): options, wiring, view seam, replay.
station_add_library(NAME station_server
  SRCS view_provider.cc replay.cc station_server_options.cc station_server.cc
  DEPS station_server_net station_server_tracking station_core station_core_tls Boost::headers
       spdlog::spdlog Threads::Threads)

# C-arm views of a CT (/api/views) on top of the ct module.
station_add_library(NAME station_server_views
  SRCS views/ct_view_provider.cc views/shot_tools.cc
  DEPS station_server station_ct spdlog::spdlog Threads::Threads)

# The demo calibration compiled in from data/demo/ (re-generated when it changes).
set(demo_calibration ${PROJECT_SOURCE_DIR}/data/demo/calibration.json)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${demo_calibration})
file(READ ${demo_calibration} STATION_DEMO_CALIBRATION_JSON)
configure_file(app/demo_data.cc.in ${CMAKE_CURRENT_BINARY_DIR}/demo_data.cc @ONLY)
set(demo_data_cc ${CMAKE_CURRENT_BINARY_DIR}/demo_data.cc)

# app/: what the executable's start-up needs (agent token, calibration card,
# the compiled-in demo calibration), then the executable itself.
station_add_library(NAME station_server_app
  SRCS app/agent_token.cc app/calibration_card.cc ${demo_data_cc}
  DEPS station_core station_core_io nlohmann_json::nlohmann_json PkgConfig::SODIUM)
# --tls auto: the self-signed certificate in the data folder.
target_sources(station_server_app PRIVATE app/self_signed_cert.cc)
target_link_libraries(station_server_app PUBLIC station_core_tls Boost::headers OpenSSL::SSL
  OpenSSL::Crypto)

station_add_executable(NAME station-server OUTPUT_NAME station-server
  SRCS app/main.cc
  DEPS station_server_app station_server station_server_views station_server_sessions
       station_server_registration station_server_setup station_server_igtl station_core_io
       CLI11::CLI11)
target_compile_definitions(station-server PRIVATE STATION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

station_add_test(NAME server_tracking_test
  SRCS tracking/synchroniser_test.cc tracking/pose_estimator_test.cc
       tracking/tracking_pipeline_test.cc tracking/frame_set_tap_test.cc
  DEPS station_server_tracking station_test_support)
target_sources(server_tracking_test PRIVATE tracking/pose_gates_test.cc)
target_sources(server_tracking_test PRIVATE tracking/multi_tool_estimator_test.cc)
if(TARGET station_server_drift)
  station_add_test(NAME server_drift_test SRCS tracking/drift_watch_test.cc
    DEPS station_server_drift station_test_support)
endif()

station_add_test(NAME server_net_test
  SRCS net/router_test.cc net/static_files_test.cc net/hub_test.cc net/camera_registry_test.cc
       net/metrics_test.cc net/token_bucket_test.cc net/url_signer_test.cc
       net/bounded_queue_test.cc net/request_checks_test.cc
  # station_server: router_test also covers the view routes (view_provider.h).
  DEPS station_server_net station_server station_test_support)

station_add_test(NAME server_app_test
  SRCS app/agent_token_test.cc app/calibration_card_test.cc app/self_signed_cert_test.cc
  DEPS station_server_app)

station_add_test(NAME server_views_test
  SRCS views/ct_view_provider_test.cc views/shot_tools_test.cc
  DEPS station_server_views station_test_support)

# Instructors, sessions and their REST routes (server/sessions/).
add_subdirectory(sessions)

# Live CT-to-world registration: fiducial capture, solve, REST routes.
station_add_library(NAME station_server_registration
  SRCS registration/registration_service.cc registration/registration_routes.cc
       registration/slicer_files.cc registration/slicer_routes.cc registration/reference_frame.cc
  DEPS station_server_sessions station_server_tracking station_core_io
       nlohmann_json::nlohmann_json spdlog::spdlog)

station_add_test(NAME server_registration_test
  SRCS registration/registration_service_test.cc registration/slicer_files_test.cc
       registration/reference_frame_test.cc registration/reference_tracking_test.cc
  DEPS station_server_registration station_server_sessions station_server_tracking
       station_test_support)

# The set-up workflow: captures, calibration jobs and history, the tool resource.
add_subdirectory(setup)

# OpenIGTLink server for 3D Slicer (issue 16).
add_subdirectory(igtl)
