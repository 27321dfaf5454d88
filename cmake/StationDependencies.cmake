# Finds the Debian-packaged dependencies (scripts/install-deps installs them).
include_guard(GLOBAL)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Threads REQUIRED)
if(STATION_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
find_package(CLI11 CONFIG REQUIRED)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
# Boost 1.81 (libboost1.81-dev) for Beast; Debian's default 1.74 is too old.
find_package(Boost 1.81 REQUIRED)
find_package(OpenSSL 3 REQUIRED)  # TLS: https/wss (issue 15)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio calib3d)
# libsodium: the agent's base64 as well as the server's hashing and tokens.
find_package(PkgConfig REQUIRED)
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)

if(NOT STATION_AGENT_ONLY)
  find_package(Ceres REQUIRED)
  find_package(GDCM REQUIRED)
  find_package(SQLite3 REQUIRED)
  # libpq: the shared PostgreSQL session store of a training centre.
  pkg_check_modules(PQ REQUIRED IMPORTED_TARGET libpq)
  pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)
  find_package(ZLIB REQUIRED)
  # OpenIGTLink (libopenigtlink-dev) for the Slicer link: Debian's config
  # names /usr/lib, so the library is found there; its headers are SYSTEM.
  find_package(OpenIGTLink REQUIRED NO_MODULE)
  find_library(OPENIGTLINK_LIBRARY OpenIGTLink HINTS ${OpenIGTLink_LIBRARY_DIRS} REQUIRED)
  if(NOT TARGET station::openigtlink)
    add_library(station::openigtlink INTERFACE IMPORTED)
    target_include_directories(station::openigtlink SYSTEM INTERFACE ${OpenIGTLink_INCLUDE_DIRS})
    target_link_libraries(station::openigtlink INTERFACE ${OPENIGTLINK_LIBRARY} Threads::Threads)
  endif()
endif()

# Third-party headers are SYSTEM so our warning flags do not apply to them.
foreach(tgt Eigen3::Eigen nlohmann_json::nlohmann_json)
  get_target_property(incs ${tgt} INTERFACE_INCLUDE_DIRECTORIES)
  if(incs)
    set_target_properties(${tgt} PROPERTIES INTERFACE_SYSTEM_INCLUDE_DIRECTORIES "${incs}")
  endif()
endforeach()

# CT volumes: NIfTI (niftilib) and NRRD (teem) readers for the ct module.
if(NOT STATION_AGENT_ONLY)
  # Debian 12's NIFTIConfig.cmake points at /usr/lib instead of the multiarch
  # folder, so the library is found directly.
  find_path(NIFTI_INCLUDE_DIR nifti2_io.h PATH_SUFFIXES nifti REQUIRED)
  find_library(NIFTI2_LIBRARY nifti2 REQUIRED)
  find_library(NIFTI_ZNZ_LIBRARY znz REQUIRED)
  if(NOT TARGET station::nifti2)
    add_library(station::nifti2 INTERFACE IMPORTED)
    target_include_directories(station::nifti2 SYSTEM INTERFACE ${NIFTI_INCLUDE_DIR})
    target_link_libraries(station::nifti2 INTERFACE ${NIFTI2_LIBRARY} ${NIFTI_ZNZ_LIBRARY} ZLIB::ZLIB m)
  endif()
  # Teem's installed config names its build tree's library path; same fix.
  find_path(TEEM_INCLUDE_DIR teem/nrrd.h REQUIRED)
  find_library(TEEM_LIBRARY teem REQUIRED)
  if(NOT TARGET station::teem)
    add_library(station::teem INTERFACE IMPORTED)
    target_include_directories(station::teem SYSTEM INTERFACE ${TEEM_INCLUDE_DIR})
    target_link_libraries(station::teem INTERFACE ${TEEM_LIBRARY})
  endif()
endif()
