#pragma once
/// @file Durability off the control loop's thread. The record commits into SQLite's write-ahead log
/// with synchronous=NORMAL (safe against a crash of the process, no fsync on the loop), and this
/// worker then fdatasyncs the log file (safe against a power cut) and says up to which commit it did.
/// What the cell reports to the world waits for that (JobJournal), so nothing is told before it is on
/// the disk, and the loop never waits for the disk itself.

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <system_error>
#include <thread>

#include "hbeam/daemon/detail/unique_fd.hpp"

namespace hbeam::daemon {

/// fdatasync of one file on its own thread, on request.
class WalSyncer {
 public:
  /// Called on the syncer's thread after a sync: the commits up to seq are durable, or ec says why not.
  using Durable = std::function<void(std::uint64_t seq, std::error_code ec)>;

  /// Syncs path (opened at the first request; it may not exist before the first commit).
  explicit WalSyncer(std::string path);
  /// Syncs what was asked for, then stops.
  ~WalSyncer();
  WalSyncer(const WalSyncer&) = delete;
  WalSyncer& operator=(const WalSyncer&) = delete;

  /// Sets who hears of each sync (may be empty); safe from any thread.
  void set_on_durable(Durable on_durable);
  /// The commits up to seq are written: make them durable (requests coalesce into one sync).
  void request(std::uint64_t seq) noexcept;
  /// The last commit made durable.
  [[nodiscard]] std::uint64_t synced() const noexcept;
  /// Syncs failed so far.
  [[nodiscard]] std::uint64_t failures() const noexcept;

 private:
  void run();
  [[nodiscard]] std::error_code sync_once();

  std::string path_;
  detail::UniqueFd fd_;  // the syncer thread's only
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::uint64_t requested_ = 0;
  std::uint64_t synced_ = 0;
  std::uint64_t failures_ = 0;
  bool stopping_ = false;
  Durable on_durable_;
  std::thread thread_;
};

}  // namespace hbeam::daemon
