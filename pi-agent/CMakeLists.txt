# station_agent: frame sources, one-pass segmentation, the WebSocket client;
# pi-agent: the executable that runs beside each camera.
# The marker config's codec on its own: the server checks pushed configs with it.
station_add_library(NAME station_marker_config SRCS marker_config.cc
  DEPS station_core nlohmann_json::nlohmann_json)

station_add_library(NAME station_agent
  SRCS config_store.cc color_lut.cc segmenter.cc synthetic_scene.cc synthetic_source.cc sim_scenes.cc
       frame_source.cc jsonl_writer.cc clock_offset.cc ws_client.cc tls_client.cc preview.cc
       agent_runner.cc
       capture/sensor_clock.cc capture/child_process.cc capture/source_spec.cc
       capture/rpicam_source.cc capture/v4l2_device.cc capture/v4l2_source.cc
  DEPS station_marker_config station_core station_core_io opencv_core opencv_imgproc opencv_imgcodecs opencv_videoio
       Boost::headers Threads::Threads spdlog::spdlog station_core_tls OpenSSL::SSL OpenSSL::Crypto
  PRIVATE_DEPS PkgConfig::SODIUM)

# Asio without its deprecated parts, as in the server's targets: tls_test and
# transport_test link both, and Asio's inline code differs with the define
# (one definition per binary; the mix crashed a TLS teardown under TSan).
target_compile_definitions(station_agent PUBLIC BOOST_ASIO_NO_DEPRECATED)

station_add_executable(NAME pi_agent OUTPUT_NAME pi-agent SRCS main.cc DEPS station_agent CLI11::CLI11)

station_add_test(NAME station_agent_test
  SRCS segmenter_test.cc segmenter_clutter_test.cc clock_offset_test.cc ws_client_test.cc synthetic_source_test.cc agent_runner_test.cc
       preview_test.cc config_store_test.cc
  DEPS station_agent PkgConfig::SODIUM
  TIMEOUT 60)
if(TARGET station_agent_test)
  add_dependencies(station_agent_test pi_agent)  # the CLI tests run the executable
endif()

# Camera capture against stand-ins: a program that writes rpicam-vid's
# streams, and a simulated UVC camera under the V4L2 code.
if(STATION_BUILD_TESTS)
  add_executable(fake_rpicam_vid capture/fake_rpicam_vid.cc)
  target_link_libraries(fake_rpicam_vid PRIVATE station_agent)
  set_target_properties(fake_rpicam_vid PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  station_apply_options(fake_rpicam_vid)
endif()
station_add_test(NAME station_capture_test
  SRCS capture/sensor_clock_test.cc capture/rpicam_source_test.cc
       capture/fake_v4l2_camera.cc capture/v4l2_source_test.cc capture/capture_cli_test.cc
  DEPS station_agent
  TIMEOUT 60)
if(TARGET station_capture_test)
  target_compile_definitions(station_capture_test
    PRIVATE FAKE_RPICAM_VID="$<TARGET_FILE:fake_rpicam_vid>")
  add_dependencies(station_capture_test fake_rpicam_vid pi_agent)  # the CLI tests run both
endif()
