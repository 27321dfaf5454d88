# Low-cost arthroscopic training station: top-level build.
cmake_minimum_required(VERSION 3.25)
project(station VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(STATION_WERROR "Treat warnings as errors on our targets" OFF)
option(STATION_SANITIZE "Build with ASan+UBSan" OFF)
option(STATION_TSAN "Build with ThreadSanitizer" OFF)
option(STATION_BUILD_TESTS "Build unit and integration tests" ON)
option(STATION_BUILD_BENCH "Build benchmarks" ON)
option(STATION_AGENT_ONLY "Build only core and pi-agent (e.g. for a Raspberry Pi)" OFF)
option(STATION_FUZZ "Build the libFuzzer targets in fuzz/ (clang only; scripts/fuzz)" OFF)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(StationHelpers)
include(StationDependencies)

if(STATION_BUILD_TESTS)
  enable_testing()
endif()

# Each folder is one library (plus its tools and tests). A module that is not
# present yet in a checkout is skipped so partial trees still build.
set(STATION_MODULES core)
if(STATION_BUILD_TESTS)
  list(APPEND STATION_MODULES tests/support)
endif()
list(APPEND STATION_MODULES pi-agent)
if(NOT STATION_AGENT_ONLY)
  list(APPEND STATION_MODULES calib ct server tests bench)
endif()
# The sanitizer build skips the Ceres-heavy calibration module to keep CI
# within its time budget (calib runs in the -Werror release build).
set(STATION_SKIP_MODULES "" CACHE STRING "Modules not to build, e.g. \"calib\"")
foreach(module IN LISTS STATION_MODULES)
  if(module IN_LIST STATION_SKIP_MODULES)
    message(STATUS "station: skipping module ${module}")
  elseif(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
if(STATION_FUZZ)
  add_subdirectory(fuzz)
endif()

# Install layout and the Debian packages (cpack): cmake/Packaging.cmake.
include(Packaging)
