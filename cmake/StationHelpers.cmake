# Helpers that give every station target the same warnings, sanitizers and
# layout: station_add_library / station_add_executable / station_add_test.
include_guard(GLOBAL)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# -Wno-missing-field-initializers: our messages and options are aggregates
# whose members all have defaults, so a brace list that names the first few
# is meant (as LLVM builds itself).
set(STATION_WARNINGS -Wall -Wextra -Wshadow -Wconversion -Wno-sign-conversion
    -Wnon-virtual-dtor -Woverloaded-virtual -Wpedantic -Wno-missing-field-initializers)
# GCC 12 at -O2/-O3 reports -Wrestrict false positives inside libstdc++'s
# inlined std::string concatenation (GCC bug 105329); the warning stays on
# for other compilers.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  list(APPEND STATION_WARNINGS -Wno-restrict)
endif()

function(station_apply_options target)
  target_compile_options(${target} PRIVATE ${STATION_WARNINGS})
  if(STATION_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  if(STATION_SANITIZE)
    target_compile_options(${target} PRIVATE -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
    target_link_options(${target} PRIVATE -fsanitize=address,undefined)
  endif()
  if(STATION_TSAN)
    target_compile_options(${target} PRIVATE -fsanitize=thread -fno-omit-frame-pointer)
    target_link_options(${target} PRIVATE -fsanitize=thread)
  endif()
  # The libFuzzer build (fuzz/): coverage hooks and ASan+UBSan on our code;
  # the fuzz targets themselves link -fsanitize=fuzzer (fuzz/CMakeLists.txt).
  if(STATION_FUZZ)
    target_compile_options(${target} PRIVATE -fsanitize=fuzzer-no-link,address,undefined
                                             -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
    target_link_options(${target} PRIVATE -fsanitize=address,undefined)
  endif()
endfunction()

# station_add_library(NAME station_core SRCS a.cc b.cc DEPS Eigen3::Eigen)
# Headers are included as "core/foo.h" from the repository root.
function(station_add_library)
  cmake_parse_arguments(ARG "" "NAME" "SRCS;DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${ARG_NAME} STATIC ${ARG_SRCS})
  target_include_directories(${ARG_NAME} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${ARG_NAME} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  station_apply_options(${ARG_NAME})
endfunction()

# station_add_executable(NAME calib SRCS main.cc DEPS station_calib)
function(station_add_executable)
  cmake_parse_arguments(ARG "" "NAME;OUTPUT_NAME" "SRCS;DEPS" ${ARGN})
  add_executable(${ARG_NAME} ${ARG_SRCS})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS})
  if(ARG_OUTPUT_NAME)
    set_target_properties(${ARG_NAME} PROPERTIES OUTPUT_NAME ${ARG_OUTPUT_NAME})
  endif()
  set_target_properties(${ARG_NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
  station_apply_options(${ARG_NAME})
  install(TARGETS ${ARG_NAME} RUNTIME DESTINATION bin)
endfunction()

# station_add_test(NAME core_test SRCS a_test.cc DEPS station_core [LABELS slow])
# One GoogleTest binary per module; each TEST() becomes its own ctest entry.
function(station_add_test)
  if(NOT STATION_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "NAME;TIMEOUT" "SRCS;DEPS;LABELS" ${ARGN})
  add_executable(${ARG_NAME} ${ARG_SRCS})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gmock GTest::gtest_main)
  set_target_properties(${ARG_NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  station_apply_options(${ARG_NAME})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 120)
  endif()
  # One variable only: gtest_discover_tests splits a ';'-separated ENVIRONMENT
  # list into separate properties. Tests run in the source dir (their
  # working directory), so STATION_SOURCE_DIR is not needed.
  set(props TIMEOUT ${ARG_TIMEOUT} ENVIRONMENT "STATION_BINARY_DIR=${PROJECT_BINARY_DIR}")
  if(ARG_LABELS)
    list(APPEND props LABELS "${ARG_LABELS}")
  endif()
  include(GoogleTest)
  gtest_discover_tests(${ARG_NAME}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
    PROPERTIES ${props}
    DISCOVERY_TIMEOUT 60)
endfunction()
