hbeam_add_test(test_protocol
  SOURCES
    crc32c_test.cpp
    frame_decoder_test.cpp
    golden_test.cpp
    messages_test.cpp
    transaction_tracker_test.cpp
  LIBS hbeam::protocol)
# The golden vectors are checked against the wire spec's own bytes.
target_compile_definitions(test_protocol PRIVATE
  HBEAM_PROTOCOL_README="${CMAKE_CURRENT_SOURCE_DIR}/../../protocol/README.md")
