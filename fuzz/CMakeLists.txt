# libFuzzer targets (STATION_FUZZ=ON, clang; the `fuzz` preset, scripts/fuzz):
# one per decoder of untrusted input. Each links the library it exercises,
# built with coverage hooks and ASan+UBSan (station_apply_options), except
# the router and the CSV writer whose libraries pull in Beast and SQLite:
# their one Beast-free source is compiled in directly to keep a cold fuzz
# build short. Seed corpora: fuzz/corpus/<target>/.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "STATION_FUZZ needs clang (libFuzzer): configure with the fuzz preset")
endif()

set(STATION_FUZZ_TARGETS "" CACHE INTERNAL "")

function(station_add_fuzzer)
  cmake_parse_arguments(ARG "" "NAME" "SRCS;DEPS;DEFS" ${ARGN})
  add_executable(${ARG_NAME} ${ARG_SRCS})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS})
  target_compile_definitions(${ARG_NAME} PRIVATE ${ARG_DEFS})
  station_apply_options(${ARG_NAME})
  target_link_options(${ARG_NAME} PRIVATE -fsanitize=fuzzer)
  set_target_properties(${ARG_NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
  set(STATION_FUZZ_TARGETS ${STATION_FUZZ_TARGETS} ${ARG_NAME} CACHE INTERNAL "")
endfunction()

station_add_fuzzer(NAME agent_message_fuzzer SRCS agent_message_fuzzer.cc DEPS station_core)
station_add_fuzzer(NAME browser_message_fuzzer SRCS browser_message_fuzzer.cc DEPS station_core)
station_add_fuzzer(NAME json_doc_fuzzer SRCS json_doc_fuzzer.cc DEPS station_core)
station_add_fuzzer(NAME file_codecs_fuzzer SRCS file_codecs_fuzzer.cc DEPS station_core)
station_add_fuzzer(NAME router_fuzzer
  SRCS router_fuzzer.cc ${PROJECT_SOURCE_DIR}/server/net/router.cc
  DEPS station_core Boost::headers spdlog::spdlog)
station_add_fuzzer(NAME csv_fuzzer
  SRCS csv_fuzzer.cc ${PROJECT_SOURCE_DIR}/server/sessions/path_export.cc
  DEPS station_core nlohmann_json::nlohmann_json)
foreach(format nrrd nii mha dcm)
  station_add_fuzzer(NAME volume_${format}_fuzzer SRCS volume_fuzzer.cc DEPS station_ct
    DEFS STATION_FUZZ_FORMAT="${format}")
endforeach()

add_custom_target(fuzzers DEPENDS ${STATION_FUZZ_TARGETS})
