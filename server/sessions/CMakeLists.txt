# station_server_sessions: instructors, trainees, recorded sessions and their
# metrics (SQLite store, accounts, recorder), their REST routes and the
# hook-up to the station server.
station_add_library(NAME station_server_sessions
  SRCS sqlite_db.cc sqlite_session_store.cc password.cc accounts.cc session_metrics.cc
       path_export.cc sample_recorder.cc session_service.cc user_command.cc session_routes.cc
       sessions_module.cc
  DEPS station_server station_server_net station_core station_core_io SQLite::SQLite3
       PkgConfig::SODIUM nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)

station_add_test(NAME session_routes_test
  SRCS session_routes_test.cc
  DEPS station_server_sessions)

# The crash-safety test runs this as a child process and kill -9s it.
# A test helper, so not installed.
if(STATION_BUILD_TESTS)
  add_executable(sessions_recording_helper recording_helper.cc)
  target_link_libraries(sessions_recording_helper PRIVATE station_server_sessions)
  set_target_properties(sessions_recording_helper PROPERTIES
    RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  station_apply_options(sessions_recording_helper)
endif()

station_add_test(NAME sessions_test
  SRCS sqlite_db_test.cc sqlite_session_store_test.cc password_test.cc accounts_test.cc
       session_metrics_test.cc path_export_test.cc path_export_mha_test.cc sample_recorder_test.cc
       session_service_test.cc user_command_test.cc
  DEPS station_server_sessions)
if(TARGET sessions_test AND TARGET sessions_recording_helper)
  add_dependencies(sessions_test sessions_recording_helper)
endif()
