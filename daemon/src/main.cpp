// hbeamd: the master-station daemon of the H-beam riveting and welding work cell.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <pthread.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdio>
#include <exception>

int main(int argc, char** argv) {
  // SIGTERM and SIGINT wait (pending) until the daemon's signal handling is installed, so a stop
  // request during start-up is a clean shutdown rather than the default kill. Threads started by
  // the daemon inherit the mask; run() unblocks it.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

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
    pthread_sigmask(SIG_UNBLOCK, &stop_signals, nullptr);
    return daemon.run();
  } catch (const hbeam::daemon::ConfigError& e) {
    spdlog::error("hbeamd: {}", e.what());
    return 1;
  } catch (const std::exception& e) {
    spdlog::error("hbeamd: cannot start: {}", e.what());
    return 1;
  }
}
