#pragma once
/// @file The status port's control protocol: one JSON request object per line, one reply object. The
/// parser does no I/O and says good or bad, in the manner of Asio's request parsers; the handler
/// checks the token, dispatches to the Cell's commands and builds the reply. StatusServer carries the
/// lines; this file knows what they mean.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "hbeam/daemon/record_reader.hpp"
#include "hbeam/daemon/status_server.hpp"

namespace hbeam::daemon {

class Cell;

/// One request line, parsed.
struct ControlRequest {
  /// Whether the line is a request.
  enum class Result {
    kGood,  ///< request and cmd hold it
    kBad,   ///< error says why not
  };
  Result result = Result::kBad;  ///< good or bad
  nlohmann::json request;        ///< the request object (good)
  std::string cmd;               ///< its "cmd" (good)
  std::string error;             ///< the error to reply (bad)
  bool repaired = false;         ///< the line was not valid UTF-8: its bad bytes were replaced by '?'
};

/// Parses one request line (without its newline): a JSON object with a string "cmd". No I/O, never
/// throws. A stray byte that is not UTF-8 (in a reason, say) is replaced, so a stop is never lost to
/// "malformed JSON".
[[nodiscard]] ControlRequest parse_control_request(std::string_view line);

/// What handle_control_line asks its caller for, beyond the cell.
struct ControlHooks {
  /// Fields merged into the metrics result (the servers' counters); may be empty.
  std::function<nlohmann::json()> metrics_extra;
  /// Answers a history page by calling reply with the whole reply object, now or later; empty: history
  /// is refused.
  std::function<void(const HistoryQuery& query, Reply reply)> history;
};

/// Answers one control request line for cell by calling reply once (history may reply later, through
/// hooks.history). Checks "cmd" and, for start, pause, resume and reset, "token"; estop needs none and
/// is never refused for its payload (a bad reason is replaced and logged). Never throws. Replies
/// {"ok": true, "result": ...} or {"ok": false, "error": ...}. Every command that changes the cell is
/// logged with peer and its outcome (refusals too).
void handle_control_line(Cell& cell, const std::string& token, const ControlHooks& hooks, std::string_view line,
                         const std::string& peer, const Reply& reply);

/// handle_control_line without hooks, answered at once (history is refused: it needs a RecordReader).
[[nodiscard]] nlohmann::json handle_control_request(Cell& cell, const std::string& token, std::string_view line,
                                                   const std::string& peer = "local");

/// The reply object for a history page: {"ok": true, "result": {"jobs": [...], "next_cursor": C}}
/// (next_cursor only when older jobs remain), or the page's error.
[[nodiscard]] nlohmann::json history_reply(HistoryPage page);

}  // namespace hbeam::daemon
