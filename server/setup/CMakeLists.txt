# station_server_setup (station::server::setup): the set-up workflow on the
# live station (issue 13, docs/setup.md): captures from the live agents
# (capture_*), calibration jobs, history and rollback (calibration_*), the
# tool resource (tool_routes), and their REST routes.
station_add_library(NAME station_server_setup
  SRCS capture_progress.cc capture_service.cc capture_routes.cc route_helpers.cc
       calibration_store.cc calibration_jobs.cc calibration_solvers.cc calibration_service.cc
       calibration_routes.cc tool_routes.cc camera_config_routes.cc camera_resolve_job.cc
  DEPS station_marker_config station_server_drift station_calib station_server_sessions station_server_net station_core station_core_io
       opencv_imgcodecs nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)

station_add_test(NAME server_setup_capture_test
  SRCS capture_progress_test.cc capture_service_test.cc capture_routes_test.cc
       camera_config_routes_test.cc
  DEPS station_server_setup station_test_support)

station_add_test(NAME server_setup_jobs_test
  SRCS calibration_store_test.cc calibration_jobs_test.cc calibration_service_test.cc
       calibration_routes_test.cc tool_routes_test.cc camera_resolve_job_test.cc
  DEPS station_server_setup station_test_support
  TIMEOUT 120)
# WandJobMatchesTheCli runs the built `calib` on the same capture.
if(TARGET server_setup_jobs_test)
  add_dependencies(server_setup_jobs_test calib)
endif()
