# A station driver's project on an installed hbeam-cell (the hbeam-cell-dev package, or
# `cmake --install BUILD --component dev --prefix P` and -DCMAKE_PREFIX_PATH=P). Built and run by
# tests/packaging against a fresh install.
cmake_minimum_required(VERSION 3.20)
project(station_driver LANGUAGES CXX)

find_package(hbeam 0.1 REQUIRED)

add_executable(station_driver main.cpp)
# hbeam::station brings hbeam::protocol, the Asio shim, Boost's headers and C++20 with it.
target_link_libraries(station_driver PRIVATE hbeam::protocol hbeam::station)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(station_driver PRIVATE -Wall -Wextra -Wpedantic -Wconversion)
endif()
