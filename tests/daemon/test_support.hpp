#pragma once
// Helpers of the daemon tests: a JSON-lines client with deadlines, temporary folders, the record.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <sqlite3.h>

#include <chrono>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace hbeam::daemon::test {

/// A fresh folder under the system temp dir, removed at destruction.
class TempDir {
 public:
  TempDir() {
    static int counter = 0;
    path_ = std::filesystem::temp_directory_path() /
            ("hbeamd-test-" + std::to_string(::getpid()) + "-" + std::to_string(++counter));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  [[nodiscard]] std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

/// A blocking JSON-lines client; every operation has a deadline.
class LineClient {
 public:
  using Duration = std::chrono::steady_clock::duration;

  [[nodiscard]] bool connect(std::uint16_t port, Duration timeout = std::chrono::seconds(5)) {
    bool done = false;
    boost::system::error_code result;
    socket_.async_connect({boost::asio::ip::make_address_v4("127.0.0.1"), port},
                          [&](const boost::system::error_code& ec) {
                            done = true;
                            result = ec;
                          });
    return wait(done, timeout) && !result;
  }

  /// Sends one raw line (a newline is appended) and reads one reply line.
  [[nodiscard]] std::optional<nlohmann::json> raw(const std::string& line,
                                                  Duration timeout = std::chrono::seconds(10)) {
    out_ = line + "\n";
    bool wrote = false;
    boost::system::error_code wec;
    boost::asio::async_write(socket_, boost::asio::buffer(out_), [&](const boost::system::error_code& ec, std::size_t) {
      wrote = true;
      wec = ec;
    });
    if (!wait(wrote, timeout) || wec) return std::nullopt;
    bool read = false;
    boost::system::error_code rec;
    boost::asio::async_read_until(socket_, boost::asio::dynamic_buffer(in_), '\n',
                                  [&](const boost::system::error_code& ec, std::size_t) {
                                    read = true;
                                    rec = ec;
                                  });
    if (!wait(read, timeout) || rec) return std::nullopt;
    const auto nl = in_.find('\n');
    const std::string reply = in_.substr(0, nl);
    in_.erase(0, nl + 1);
    auto j = nlohmann::json::parse(reply, nullptr, false);
    if (j.is_discarded()) return std::nullopt;
    return j;
  }

  /// Sends a request object and reads its reply.
  [[nodiscard]] std::optional<nlohmann::json> request(const nlohmann::json& req,
                                                      Duration timeout = std::chrono::seconds(10)) {
    return raw(req.dump(), timeout);
  }

 private:
  bool wait(bool& done, Duration timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    io_.restart();
    while (!done && std::chrono::steady_clock::now() < deadline) io_.run_one_for(std::chrono::milliseconds(50));
    if (!done) {
      boost::system::error_code ignored;
      socket_.close(ignored);
      io_.restart();
      io_.run_for(std::chrono::milliseconds(100));
    }
    return done;
  }

  boost::asio::io_context io_;
  boost::asio::ip::tcp::socket socket_{io_};
  std::string out_;
  std::string in_;
};

/// Rows of a query on a database file, each column as text ("" for NULL).
inline std::vector<std::vector<std::string>> query(const std::string& db, const std::string& sql) {
  std::vector<std::vector<std::string>> rows;
  sqlite3* h = nullptr;
  if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    sqlite3_close(h);
    return rows;
  }
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr) == SQLITE_OK) {
    while (sqlite3_step(st) == SQLITE_ROW) {
      std::vector<std::string> row;
      for (int c = 0; c < sqlite3_column_count(st); ++c) {
        const unsigned char* t = sqlite3_column_text(st, c);
        row.emplace_back(t ? reinterpret_cast<const char*>(t) : "");
      }
      rows.push_back(std::move(row));
    }
  }
  sqlite3_finalize(st);
  sqlite3_close(h);
  return rows;
}

/// A sanitizer slows the master several times over while the emulated stations keep their clock;
/// tests that time a cell against them run it this many times slower, so that the master keeps the
/// same margin against the stations' watchdogs (300 ms of station time) as in a plain build.
#ifdef HBEAM_SANITIZED
inline constexpr double kSanitizerSlowdown = 5.0;
#else
inline constexpr double kSanitizerSlowdown = 1.0;
#endif

/// A test's time scale, slowed under a sanitizer.
[[nodiscard]] constexpr double test_time_scale(double scale) noexcept { return scale / kSanitizerSlowdown; }

/// Polls status until pred(status) holds or the deadline passes; returns the last status.
template <class Pred>
std::optional<nlohmann::json> wait_status(LineClient& c, Pred pred, std::chrono::seconds deadline) {
  const auto end = std::chrono::steady_clock::now() + deadline;
  std::optional<nlohmann::json> last;
  while (std::chrono::steady_clock::now() < end) {
    auto r = c.request({{"cmd", "status"}});
    if (!r) return last;
    last = (*r)["result"];
    if (pred(*last)) return last;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return last;
}

/// Sends a command until the cell accepts it or refuses it for another reason than the stations not
/// being ready (a link still down: "cannot start/resume/reset"), or the deadline passes; returns
/// the last reply.
[[gnu::noinline]] inline std::optional<nlohmann::json> request_when_ready(LineClient& c, const nlohmann::json& request,
                                                        std::chrono::seconds deadline) {
  const auto end = std::chrono::steady_clock::now() + deadline;
  std::optional<nlohmann::json> r;
  while (std::chrono::steady_clock::now() < end) {
    r = c.request(request);
    if (!r || !r->is_object()) return r;
    const nlohmann::json& reply = *r;
    if (reply.contains("ok") && reply.at("ok") == true) return r;
    const std::string error = reply.contains("error") ? reply.at("error").dump() : std::string();
    if (error.find("cannot start") == std::string::npos && error.find("cannot resume") == std::string::npos &&
        error.find("cannot reset") == std::string::npos)
      return r;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return r;
}

/// After a restart the cell waits for an operator: job.resume with the token, sent until the cell
/// accepts it (request_when_ready); true when accepted.
inline bool resume_when_ready(LineClient& c, const std::string& token, std::chrono::seconds deadline) {
  const auto r = request_when_ready(c, {{"cmd", "job.resume"}, {"token", token}}, deadline);
  return r && (*r).value("ok", false);
}

}  // namespace hbeam::daemon::test
