# One interface target carries the project's warnings and sanitizers; every module links it
# privately and only in the build tree ($<BUILD_INTERFACE:...>), so the flags never leak to consumers
# of an installed library and the target is not part of the exported package.
add_library(hbeam_options INTERFACE)
add_library(hbeam::options ALIAS hbeam_options)

target_compile_options(hbeam_options INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wsign-conversion
  -Wnon-virtual-dtor -Wold-style-cast -Woverloaded-virtual -Wnull-dereference
  -Wdouble-promotion -Wimplicit-fallthrough)
# Every target links this, so all translation units agree on the instruction set (Eigen's
# vectorised types must not differ between them).
if(HBEAM_AVX2)
  target_compile_options(hbeam_options INTERFACE -march=x86-64-v3)
endif()
if(HBEAM_WERROR)
  target_compile_options(hbeam_options INTERFACE -Werror)
endif()

if(HBEAM_SANITIZE)
  string(REPLACE ";" "," hbeam_sanitizers "${HBEAM_SANITIZE}")
  target_compile_options(hbeam_options INTERFACE -fsanitize=${hbeam_sanitizers} -fno-omit-frame-pointer
                                                 -fno-sanitize-recover=all)
  target_link_options(hbeam_options INTERFACE -fsanitize=${hbeam_sanitizers})
  # Tests that run a cell against emulated stations slow the cell down by as much as the sanitizer
  # slows the master (tests/daemon/test_support.hpp).
  target_compile_definitions(hbeam_options INTERFACE HBEAM_SANITIZED=1)
  # TSan does not model std::atomic_thread_fence, which Asio's fenced blocks use when a handler runs
  # inline; without them Asio orders through its mutexes, which TSan sees.
  if("thread" IN_LIST HBEAM_SANITIZE)
    target_compile_definitions(hbeam_options INTERFACE BOOST_ASIO_DISABLE_FENCED_BLOCK)
  endif()
endif()

# Fuzzing builds (clang): every library carries coverage instrumentation and ASan/UBSan, so that a
# harness linking a module library explores and checks its code, not only the harness's own.
if(HBEAM_BUILD_FUZZERS AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  target_compile_options(hbeam_options INTERFACE -g -fsanitize=fuzzer-no-link,address,undefined
                                                 -fno-sanitize-recover=undefined)
  target_compile_definitions(hbeam_options INTERFACE HBEAM_SANITIZED=1)
  target_link_options(hbeam_options INTERFACE -fsanitize=address,undefined)
endif()

# A module library: sources under src/, public headers under include/hbeam/<module>/. Its exported
# name (cmake/install.cmake) is hbeam::<name>, the same as its alias here.
function(hbeam_add_module name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(hbeam_${name} STATIC ${ARG_SOURCES})
  add_library(hbeam::${name} ALIAS hbeam_${name})
  set_target_properties(hbeam_${name} PROPERTIES EXPORT_NAME ${name})
  target_include_directories(hbeam_${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  # The public headers are C++20 (std::span, defaulted comparisons): a consumer compiles them as such.
  target_compile_features(hbeam_${name} PUBLIC cxx_std_20)
  target_link_libraries(hbeam_${name} PUBLIC ${ARG_PUBLIC_DEPS}
                                      PRIVATE $<BUILD_INTERFACE:hbeam::options> ${ARG_PRIVATE_DEPS})
endfunction()
