if(TARGET pt_wire)
  pt_add_gtest(test_wire
    SOURCES test_codec.cpp test_stream.cpp test_hid.cpp test_auth.cpp test_time_sync.cpp
            test_vectors.cpp test_lock_label.cpp
    LIBS pt_wire nlohmann_json::nlohmann_json)
endif()

# The libFuzzer run (the fuzzer is built by the clang `fuzz` configuration into build/fuzz).
set(PT_WIRE_FUZZER ${PROJECT_SOURCE_DIR}/build/fuzz/sdk/wire/fuzz/fuzz_wire
    CACHE FILEPATH "wire fuzzer binary that the wire_fuzz test runs")
add_test(NAME wire_fuzz
         COMMAND ${PROJECT_SOURCE_DIR}/sdk/wire/fuzz/run_fuzz.sh ${PT_WIRE_FUZZER}
                 ${PROJECT_SOURCE_DIR}/tests/vectors ${CMAKE_CURRENT_BINARY_DIR}/fuzz 45)
set_tests_properties(wire_fuzz PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
