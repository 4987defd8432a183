# The station wire protocol: frames, payloads, CRC-32C, decoder. No I/O, no project dependencies.
hbeam_add_module(protocol
  SOURCES
    src/codes.cpp
    src/crc32c.cpp
    src/errors.cpp
    src/frame.cpp
    src/frame_decoder.cpp
    src/messages.cpp
    src/transaction_tracker.cpp)
# Installed for station drivers (cmake/install.cmake), which may link it into a shared library (a
# controller plugin): position-independent code.
set_target_properties(hbeam_protocol PROPERTIES POSITION_INDEPENDENT_CODE ON)

# libFuzzer harness for the decoder: clang only. The protocol sources are compiled into the harness
# itself so that they carry the fuzzer's coverage instrumentation and sanitizers.
if(HBEAM_BUILD_FUZZERS)
  if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    add_executable(frame_decoder_fuzzer
      fuzz/frame_decoder_fuzzer.cpp
      src/codes.cpp
      src/crc32c.cpp
      src/errors.cpp
      src/frame.cpp
      src/frame_decoder.cpp
      src/messages.cpp
      src/transaction_tracker.cpp)
    target_include_directories(frame_decoder_fuzzer PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
    target_compile_options(frame_decoder_fuzzer PRIVATE -g -fsanitize=fuzzer,address,undefined
                                                        -fno-sanitize-recover=undefined)
    target_link_options(frame_decoder_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(frame_decoder_fuzzer PRIVATE hbeam::options)
  else()
    message(WARNING "HBEAM_BUILD_FUZZERS needs clang (CMAKE_CXX_COMPILER_ID is ${CMAKE_CXX_COMPILER_ID}); "
                    "frame_decoder_fuzzer is not built")
  endif()
endif()
