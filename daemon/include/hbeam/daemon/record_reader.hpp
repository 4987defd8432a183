#pragma once
/// @file Reading the production record off the control thread: a read-only SQLite connection of its
/// own (WAL lets it read while the cell writes) on one worker thread. History comes in pages bounded
/// in jobs and in bytes, so neither the loop nor a reply line grows with the record.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>

namespace hbeam::daemon {

/// Most jobs in one history page.
inline constexpr int kMaxHistoryPage = 100;
/// Jobs in a history page when the request names no limit.
inline constexpr int kDefaultHistoryPage = 20;
/// Most bytes of jobs' JSON in one page: well under the 1 MiB line a client reads.
inline constexpr std::size_t kMaxHistoryBytes = 512U * 1024U;

/// One history request: the newest `limit` jobs older than `cursor` (0: from the newest).
struct HistoryQuery {
  int limit = kDefaultHistoryPage;  ///< 1..kMaxHistoryPage
  std::int64_t cursor = 0;          ///< a next_cursor from the previous page, or 0
};

/// One page of history.
struct HistoryPage {
  std::string error;                      ///< empty on success
  nlohmann::json jobs = nlohmann::json::array();  ///< newest first, each as JobRow::to_json
  std::optional<std::int64_t> next_cursor;  ///< set when older jobs remain: the cursor of the next page
};

/// A read-only view of the record at path, queried on its own worker thread, which runs at a lower
/// priority (nice +10) than the control loop's: a burst of queries never competes with the loop.
class RecordReader {
 public:
  /// Turns a page into its reply text, on the worker thread (so the loop's thread only writes it).
  using Formatter = std::function<std::string(HistoryPage)>;
  /// Receives the text on the io_context given to async_history.
  using TextHandler = std::function<void(std::string)>;

  /// Starts the worker; the database is opened read-only on first use (so the writer creates it first).
  explicit RecordReader(std::string path);
  /// Stops the worker after the query in progress; queued queries are dropped.
  ~RecordReader();
  RecordReader(const RecordReader&) = delete;
  RecordReader& operator=(const RecordReader&) = delete;

  /// Runs query and format on the worker thread and posts the text to reply_to, where done is called.
  void async_history(const HistoryQuery& query, Formatter format, boost::asio::any_io_executor reply_to,
                     TextHandler done);
  /// Runs query on the calling thread (tests, the fuzzer); not concurrently with the worker.
  [[nodiscard]] HistoryPage history(const HistoryQuery& query);
  /// Queries waiting or running on the worker now.
  [[nodiscard]] std::size_t pending() const noexcept;

  struct Db;  ///< the connection, owned by whichever thread queries

 private:
  std::string path_;
  std::unique_ptr<Db> db_;
  boost::asio::io_context worker_io_;
  std::optional<boost::asio::executor_work_guard<boost::asio::io_context::executor_type>> work_;
  std::thread worker_;
  std::shared_ptr<std::atomic<std::size_t>> pending_;
};

}  // namespace hbeam::daemon
