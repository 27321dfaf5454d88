# station_core: pure geometry and protocol code (no I/O, threads or clocks).
station_add_library(NAME station_core
  SRCS check.cc rigid_transform.cc camera.cc dlt.cc triangulation.cc rigid_fit.cc
       registration.cc json_doc.cc files.cc protocol.cc agent_reply.cc one_euro_filter.cc
       reprojection_pose.cc
  DEPS Eigen3::Eigen nlohmann_json::nlohmann_json)

# station_core_io: file reading and atomic writing, at the edge of the core.
station_add_library(NAME station_core_io SRCS io/file_io.cc io/data_folder.cc DEPS station_core)
station_add_test(NAME core_io_test SRCS io/data_folder_test.cc
  DEPS station_core_io station_test_support)
# TLS certificate fingerprints (server and agent share the format).
station_add_library(NAME station_core_tls SRCS io/tls_fingerprint.cc
  DEPS station_core OpenSSL::Crypto)

station_add_test(NAME core_test
  SRCS camera_test.cc dlt_test.cc triangulation_test.cc rigid_fit_test.cc registration_test.cc
       files_test.cc protocol_test.cc agent_reply_test.cc one_euro_filter_test.cc
       reprojection_pose_test.cc
  DEPS station_core station_test_support)
