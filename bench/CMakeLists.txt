# Benchmarks: plain executables that print tables; never part of ctest.
if(NOT STATION_BUILD_BENCH)
  return()
endif()

# Tip accuracy of the thesis' pipeline beside ours on the synthetic rig.
if(TARGET station_test_support)
  station_add_executable(NAME thesis_pipeline_bench SRCS thesis_pipeline_bench.cc
    DEPS station_core station_test_support CLI11::CLI11)
endif()

# Several tools sharing colour classes: per-instant cost with 1, 2, 4 tools.
if(TARGET station_server_tracking AND TARGET station_test_support)
  station_add_executable(NAME multi_tool_bench SRCS multi_tool_bench.cc
    DEPS station_server_tracking station_test_support CLI11::CLI11)
endif()

# station-server: latency, ingestion and accuracy against the noise floor.
if(TARGET station_server AND TARGET station_ws_test_client)
  station_add_executable(NAME server_bench SRCS server_bench.cc
    DEPS station_server station_test_support station_ws_test_client CLI11::CLI11)
endif()

# CT: DRR timings against plastimatch, preview and JPEG encode.
if(TARGET station_ct)
  station_add_executable(NAME drr_bench SRCS drr_bench.cc DEPS station_ct station_core_io CLI11::CLI11)
endif()

# Cold CT loads against a warm read and a zlib inflate of the same bytes.
if(TARGET station_ct)
  station_add_executable(NAME ct_load_bench SRCS ct_load_bench.cc DEPS station_ct ZLIB::ZLIB CLI11::CLI11
                         spdlog::spdlog)
endif()

# C-arm previews: one render.jpg frame of a drag (256^2) and of a release (512^2).
if(TARGET station_server_views)
  station_add_executable(NAME carm_preview_bench SRCS carm_preview_bench.cc
    DEPS station_server_views station_core_io CLI11::CLI11)
endif()

# pi-agent: one-pass segmentation against the thesis' four-pass method.
if(TARGET station_agent)
  station_add_executable(NAME segmentation_bench SRCS segmentation_bench.cc DEPS station_agent)
  # ... and in cluttered scenes: marker-coloured rectangles, photographs.
  station_add_executable(NAME segmentation_clutter_bench SRCS segmentation_clutter_bench.cc
    DEPS station_agent CLI11::CLI11)
endif()

# Calibration: tip accuracy of chessboard + wand calibration against the
# perfect-calibration floor and the thesis' DLT.
if(TARGET station_calib AND TARGET station_test_support)
  station_add_executable(NAME calib_accuracy_bench SRCS calib_accuracy_bench.cc
    DEPS station_calib station_test_support)
endif()

# Set-up workflow: the tip error of the e2e's kept files split into stages.
if(TARGET station_calib AND TARGET station_test_support)
  station_add_executable(NAME setup_error_budget SRCS setup_error_budget.cc
    DEPS station_calib station_core_io station_test_support CLI11::CLI11)
endif()

# Rig choice: the per-pose tip floor over camera distance, focal length and
# workspace (issue 13's targets).
if(TARGET station_test_support)
  station_add_executable(NAME tip_floor_bench SRCS tip_floor_bench.cc
    DEPS station_core station_core_io station_test_support CLI11::CLI11)
endif()

# Session stores: N stations at 120 Hz into one PostgreSQL against SQLite.
if(TARGET station_pg_test_cluster)
  station_add_executable(NAME session_store_bench SRCS session_store_bench.cc
    DEPS station_pg_test_cluster CLI11::CLI11)
endif()
