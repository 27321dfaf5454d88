# ct: CT volumes (DICOM, NIfTI, NRRD, MetaImage, InVesalius), C-arm geometry,
# DRR rendering and JPEG; the station-ct CLI.
station_add_library(NAME station_ct
  SRCS volume.cc volume_io.cc volume_cache.cc nifti_io.cc nrrd_io.cc metaimage_io.cc inv3_io.cc dicom_io.cc
       dicom_meta_check.cc carm_geometry.cc image.cc jpeg.cc cpu_drr_renderer.cc metal_composite.cc phantom.cc
       downsample.cc
  DEPS station_core Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE_DEPS gdcmMSFF station::nifti2 station::teem ZLIB::ZLIB PkgConfig::TURBOJPEG spdlog::spdlog
               Threads::Threads)

station_add_executable(NAME station_ct_cli OUTPUT_NAME station-ct
  SRCS station_ct_main.cc
  DEPS station_ct station_core_io CLI11::CLI11 spdlog::spdlog)

station_add_test(NAME ct_test
  SRCS volume_io_test.cc volume_cache_test.cc dicom_io_test.cc carm_geometry_test.cc cpu_drr_renderer_test.cc
       jpeg_test.cc phantom_test.cc metal_composite_test.cc downsample_test.cc
  DEPS station_ct)
