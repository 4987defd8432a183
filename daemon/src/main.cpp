// hbeamd: the master-station daemon of the H-beam riveting and welding work cell.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <spdlog/spdlog.h>

#include <cstdio>
#include <exception>

int main(int argc, char** argv) {
  hbeam::daemon::CommandLine cl;
  try {
    cl = hbeam::daemon::parse_command_line(argc, argv);
  } catch (const hbeam::daemon::ConfigError& e) {
    std::fprintf(stderr, "hbeamd: error: %s\n%s", e.what(), hbeam::daemon::usage());
    return 2;
  }
  if (cl.help) {
    std::fputs(hbeam::daemon::usage(), stdout);
    return 0;
  }
  try {
    hbeam::daemon::Daemon daemon(cl.config);
    return daemon.run();
  } catch (const hbeam::daemon::ConfigError& e) {
    spdlog::error("hbeamd: {}", e.what());
    return 1;
  } catch (const std::exception& e) {
    spdlog::error("hbeamd: cannot start: {}", e.what());
    return 1;
  }
}
