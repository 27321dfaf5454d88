# station_server_sessions: instructors, trainees, recorded sessions and their
# metrics (SQLite store, accounts, recorder), their REST routes and the
# hook-up to the station server.
station_add_library(NAME station_server_sessions
  SRCS sqlite_db.cc sqlite_session_store.cc password.cc accounts.cc session_metrics.cc carm_views.cc
       path_export.cc sample_recorder.cc session_service.cc user_command.cc session_routes.cc
       sessions_module.cc pg_connection.cc pg_session_store.cc store_factory.cc retention.cc
       request_body.cc account_routes.cc
  DEPS station_server station_server_net station_core station_core_io SQLite::SQLite3 PkgConfig::PQ
       PkgConfig::SODIUM nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)

station_add_test(NAME session_routes_test
  SRCS session_routes_test.cc account_routes_test.cc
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
  SRCS sqlite_db_test.cc sqlite_session_store_test.cc session_store_contract.cc
       pg_connection_test.cc password_test.cc accounts_test.cc
       session_metrics_test.cc carm_views_test.cc path_export_test.cc path_export_mha_test.cc sample_recorder_test.cc
       session_service_test.cc user_command_test.cc retention_test.cc lost_answer_store_test.cc
  DEPS station_server_sessions)
if(TARGET sessions_test AND TARGET sessions_recording_helper)
  add_dependencies(sessions_test sessions_recording_helper)
endif()

# A throw-away PostgreSQL (initdb + pg_ctl) for the PostgreSQL tests and the
# store benchmark.
if(STATION_BUILD_TESTS OR STATION_BUILD_BENCH)
  station_add_library(NAME station_pg_test_cluster SRCS pg_test_cluster.cc
    DEPS station_server_sessions)
endif()

# The PostgreSQL store against a real server. One ctest test for the whole
# binary (not one per gtest case), so that one cluster serves every case,
# each with a fresh database; cases skip loudly when PostgreSQL is missing.
if(STATION_BUILD_TESTS)
  add_executable(sessions_pg_test pg_session_store_test.cc session_store_contract.cc)
  target_link_libraries(sessions_pg_test PRIVATE station_pg_test_cluster station_server_sessions
    GTest::gtest GTest::gtest_main)
  set_target_properties(sessions_pg_test PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  station_apply_options(sessions_pg_test)
  add_dependencies(sessions_pg_test sessions_recording_helper)
  add_test(NAME sessions_pg_test COMMAND sessions_pg_test WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(sessions_pg_test PROPERTIES TIMEOUT 300
    ENVIRONMENT "STATION_BINARY_DIR=${PROJECT_BINARY_DIR}")
endif()
