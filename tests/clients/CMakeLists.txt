# The client programs run as processes against an in-process test daemon.
find_package(SQLite3 REQUIRED)

hbeam_add_test(test_clients
  SOURCES
    hbeamctl_test.cpp
  LIBS hbeam::daemon SQLite::SQLite3)
target_include_directories(test_clients PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../daemon)
add_dependencies(test_clients hbeamctl)
target_compile_definitions(test_clients PRIVATE HBEAMCTL_PATH="$<TARGET_FILE:hbeamctl>")
