# cmake -DHBEAM_BUILD_DIR=... -DEXAMPLE_DIR=... -DWORK_DIR=... -DGENERATOR=... -DMAKE_PROGRAM=...
#       -DCXX_COMPILER=... -P consumer_test.cmake
# Installs the dev component of a built hbeam-cell into WORK_DIR/prefix, checks what the package
# exports, builds EXAMPLE_DIR against it and runs the program. Any failure is a FATAL_ERROR.

function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    list(JOIN ARGN " " cmd)
    message(FATAL_ERROR "failed (${rc}): ${cmd}\n${out}\n${err}")
  endif()
  set(run_output "${out}" PARENT_SCOPE)
endfunction()

set(prefix ${WORK_DIR}/prefix)
set(build ${WORK_DIR}/build)
file(REMOVE_RECURSE ${WORK_DIR})

# 1. The install an integrator makes (the same files as the hbeam-cell-dev package).
run(${CMAKE_COMMAND} --install ${HBEAM_BUILD_DIR} --prefix ${prefix} --component dev)
file(GLOB_RECURSE config_files ${prefix}/*/hbeamConfig.cmake)
file(GLOB_RECURSE version_files ${prefix}/*/hbeamConfigVersion.cmake)
file(GLOB_RECURSE libs ${prefix}/*/libhbeam_*.a)
file(GLOB_RECURSE targets_files ${prefix}/*/hbeamTargets.cmake)
if(NOT config_files OR NOT version_files OR NOT targets_files)
  message(FATAL_ERROR "no package config under ${prefix}")
endif()
list(LENGTH libs lib_count)
if(NOT lib_count EQUAL 2)
  message(FATAL_ERROR "expected libhbeam_protocol.a and libhbeam_station.a, found: ${libs}")
endif()
foreach(header hbeam/protocol/frame.hpp hbeam/station/station_client.hpp hbeam/station/detail/asio.hpp)
  if(NOT EXISTS ${prefix}/include/${header})
    message(FATAL_ERROR "header not installed: include/${header}")
  endif()
endforeach()

# 2. The exported targets carry usage requirements only: not the project's warnings, -march, -Werror
# or sanitizers (hbeam::options is build-tree only).
file(READ ${targets_files} exported)
foreach(target hbeam::protocol hbeam::station hbeam::asio)
  string(FIND "${exported}" "add_library(${target} " at)
  if(at EQUAL -1)
    message(FATAL_ERROR "${target} is not exported")
  endif()
endforeach()
foreach(leak "hbeam::options" "hbeam_options" "-W" "-march" "-fsanitize")
  string(FIND "${exported}" "${leak}" at)
  if(NOT at EQUAL -1)
    message(FATAL_ERROR "the exported targets mention ${leak}")
  endif()
endforeach()

# 3. The consumer, found through CMAKE_PREFIX_PATH alone (no package registry).
run(${CMAKE_COMMAND} -S ${EXAMPLE_DIR} -B ${build} -G ${GENERATOR} -DCMAKE_MAKE_PROGRAM=${MAKE_PROGRAM}
    -DCMAKE_CXX_COMPILER=${CXX_COMPILER} -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH=${prefix}
    -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF)
file(STRINGS ${build}/CMakeCache.txt hbeam_dir REGEX "^hbeam_DIR:")
string(FIND "${hbeam_dir}" "${prefix}/" at)
if(NOT at GREATER -1)
  message(FATAL_ERROR "find_package(hbeam) did not find the temp install: ${hbeam_dir}")
endif()
run(${CMAKE_COMMAND} --build ${build} -j 1)

# 4. Its output: the frame round trip and the emulated W2's identity.
run(${build}/station_driver)
message("${run_output}")
foreach(line
    "encoded 30 bytes: 48 42 01 01 00 07 02 03 00 10 "
    "decoded: request move_base station 2 transaction 7 target_y 3.50 speed 1.50"
    "identify: welder id 2 track \\[1.0, 8.0\\] vmax 3.0 home 8.0"
    "station_driver: ok")
  if(NOT run_output MATCHES "${line}")
    message(FATAL_ERROR "station_driver's output lacks \"${line}\"")
  endif()
endforeach()
message("packaging test: ${lib_count} libraries, config in ${config_files}, example built and run")
