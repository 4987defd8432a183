# The MQTT / Sparkplug B tests against a real broker: Debian's mosquitto, started by each test on an
# ephemeral loopback port with a password file and an ACL (mosquitto_broker.hpp), in a folder of the
# build tree. The birth/data/death sequence is also decoded by Python's protobuf (decode_sparkplug.py)
# with classes protoc generates here from our .proto.
set(HBEAM_SPARKPLUG_PY ${CMAKE_CURRENT_BINARY_DIR}/python)
add_custom_command(
  OUTPUT ${HBEAM_SPARKPLUG_PY}/sparkplug_b_pb2.py
  COMMAND ${CMAKE_COMMAND} -E make_directory ${HBEAM_SPARKPLUG_PY}
  COMMAND protobuf::protoc --proto_path=${PROJECT_SOURCE_DIR}/sparkplug/proto --python_out=${HBEAM_SPARKPLUG_PY}
          ${PROJECT_SOURCE_DIR}/sparkplug/proto/sparkplug_b.proto
  DEPENDS ${PROJECT_SOURCE_DIR}/sparkplug/proto/sparkplug_b.proto
  COMMENT "protoc --python_out: sparkplug_b_pb2.py for the independent decoder")
add_custom_target(sparkplug_python DEPENDS ${HBEAM_SPARKPLUG_PY}/sparkplug_b_pb2.py)

# Debian's interpreter, which python3-protobuf is installed for (another python3 may come first on PATH).
find_program(HBEAM_DEBIAN_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT HBEAM_DEBIAN_PYTHON)
  set(HBEAM_DEBIAN_PYTHON python3)
endif()

# Each test runs alone (RUN_SERIAL): a cell with its broker beside the suite's pace tests (the live sweep,
# the integration tests' step counts) made them miss their step budgets under make test's -j2, and the
# ten-cell test takes both cores. The two executables: the ten cells apart, everything else together.
function(hbeam_mqtt_test name)
  add_executable(${name} ${ARGN} ../daemon/log_registry_first.cpp)
  target_link_libraries(${name} PRIVATE hbeam::clients hbeam::daemon hbeam::mqtt hbeam::sparkplug SQLite::SQLite3
                                        GTest::gtest GTest::gmock GTest::gtest_main hbeam::options)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)
  add_dependencies(${name} hbeamd hbeam-fleet sparkplug_python)
endfunction()

hbeam_mqtt_test(test_mqtt
  bd_seq_file_test.cpp
  mqtt_client_test.cpp
  mqtt_config_test.cpp
  mqtt_edge_node_test.cpp
  mqtt_death_test.cpp
  host_view_test.cpp
  mqtt_metrics_test.cpp)
hbeam_mqtt_test(test_mqtt_fleet mqtt_fleet_test.cpp)

foreach(t test_mqtt test_mqtt_fleet)
  target_include_directories(${t} PRIVATE ${PROJECT_SOURCE_DIR}/tests/daemon)
  target_compile_definitions(${t} PRIVATE
    HBEAMD_PATH="$<TARGET_FILE:hbeamd>"
    HBEAM_FLEET_PATH="$<TARGET_FILE:hbeam-fleet>"
    HBEAM_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp"
    HBEAM_PYTHON="${HBEAM_DEBIAN_PYTHON}"
    HBEAM_PY_DECODER="${CMAKE_CURRENT_SOURCE_DIR}/decode_sparkplug.py"
    HBEAM_PY_PATH="${HBEAM_SPARKPLUG_PY}")
endforeach()
