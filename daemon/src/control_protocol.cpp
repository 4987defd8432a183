#include "hbeam/daemon/control_protocol.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <optional>

#include "hbeam/daemon/cell.hpp"
#include "hbeam/daemon/server_guard.hpp"
#include "hbeam/sim/job.hpp"
#include "hbeam/sim/job_generator.hpp"

namespace hbeam::daemon {

using nlohmann::json;

namespace {

json error_reply(const std::string& message) { return {{"ok", false}, {"error", message}}; }

json to_reply(const CommandReply& r) {
  if (!r.ok) return error_reply(r.error);
  return {{"ok", true}, {"result", r.result}};
}

// Commands that change the cell. All but estop need the token.
bool changes_cell(const std::string& cmd) {
  return cmd == "job.start" || cmd == "job.pause" || cmd == "job.resume" || cmd == "estop" || cmd == "reset";
}

bool token_matches(const std::string& expected, const json& request) {
  const auto it = request.find("token");
  if (it == request.end() || !it->is_string()) return false;
  const auto& got = it->get_ref<const std::string&>();
  if (got.size() != expected.size()) return false;
  unsigned char diff = 0;  // constant time in the token's length
  for (std::size_t i = 0; i < got.size(); ++i)
    diff = static_cast<unsigned char>(diff | (static_cast<unsigned char>(got[i]) ^ static_cast<unsigned char>(expected[i])));
  return diff == 0;
}

json start_job(Cell& cell, const json& req, const sim::CellParams& params) {
  const bool has_plates = req.contains("plates");
  const bool has_count = req.contains("count");
  if (has_plates == has_count) return error_reply("job.start needs either \"plates\" or \"count\" (with \"seed\")");
  if (has_plates) {
    const sim::JobParseResult parsed = sim::parse_jobs(json{{"plates", req["plates"]}}, params);
    if (!parsed.ok()) return error_reply("bad job: " + parsed.error);
    return to_reply(cell.start_job(parsed.jobs.front(), std::nullopt));
  }
  const json& count = req["count"];
  if (!count.is_number_unsigned() && !count.is_number_integer()) return error_reply("count: expected an integer");
  const auto n = count.get<std::int64_t>();
  if (n < 1 || n > params.max_plates) return error_reply("count: must be 1.." + std::to_string(params.max_plates));
  std::uint64_t seed = 1;
  if (req.contains("seed")) {
    const json& s = req["seed"];
    if (!s.is_number_unsigned() && !(s.is_number_integer() && s.get<std::int64_t>() >= 0))
      return error_reply("seed: expected a non-negative integer");
    seed = s.get<std::uint64_t>();
  }
  try {
    const sim::Job job = sim::generate_job(static_cast<std::size_t>(n), seed, params);
    return to_reply(cell.start_job(job, seed));
  } catch (const std::exception& e) {
    return error_reply(std::string("cannot generate the job: ") + e.what());
  }
}

// A stop button: anyone who reaches the port may press it, whatever else the request holds.
json emergency_stop(Cell& cell, const json& req, const std::string& peer) {
  const auto it = req.find("reason");
  const StopReason reason = sanitize_stop_reason(it == req.end() ? nullptr : &*it);
  if (!reason.problem.empty()) spdlog::warn("control: estop from {}: {}; recorded as '{}'", peer, reason.problem, reason.text);
  return to_reply(cell.estop("estop: " + reason.text));
}

// Parses limit and cursor; nullopt with error set on a bad value.
std::optional<HistoryQuery> history_query(const json& req, std::string& error) {
  HistoryQuery q;
  if (const auto it = req.find("limit"); it != req.end()) {
    if (!it->is_number_integer()) {
      error = "limit: expected an integer";
      return std::nullopt;
    }
    // Larger limits are capped, not refused: the reply says where the next page starts.
    q.limit = static_cast<int>(std::clamp<std::int64_t>(it->get<std::int64_t>(), 1, kMaxHistoryPage));
  }
  if (const auto it = req.find("cursor"); it != req.end() && !it->is_null()) {
    if (!it->is_number_integer() || it->get<std::int64_t>() < 1) {
      error = "cursor: expected a next_cursor from a previous reply (a positive integer)";
      return std::nullopt;
    }
    q.cursor = it->get<std::int64_t>();
  }
  return q;
}

json answer_control_request(Cell& cell, const std::string& token, const ControlHooks& hooks, const json& req,
                            const std::string& cmd, const std::string& peer) {
  try {
    if (cmd == "status") return {{"ok", true}, {"result", cell.status()}};
    if (cmd == "metrics") {
      json result = cell.metrics();
      if (hooks.metrics_extra && result.is_object()) {
        const json extra = hooks.metrics_extra();
        if (extra.is_object())
          for (const auto& [k, v] : extra.items()) result[k] = v;
      }
      return {{"ok", true}, {"result", std::move(result)}};
    }
    if (cmd == "estop") return emergency_stop(cell, req, peer);
    if (!changes_cell(cmd)) return error_reply("unknown command '" + cmd + "'");
    if (!token_matches(token, req)) return error_reply("missing or wrong token");
    if (cmd == "job.start") return start_job(cell, req, cell.params());
    if (cmd == "job.pause") return to_reply(cell.pause());
    if (cmd == "job.resume") return to_reply(cell.resume());
    return to_reply(cell.reset());
  } catch (const std::exception& e) {
    // Only a bug gets here (e.g. a JSON type error); the connection and the cell stay usable.
    return error_reply(std::string("internal error: ") + e.what());
  }
}

}  // namespace

ControlRequest parse_control_request(std::string_view line) {
  ControlRequest out;
  out.repaired = !is_valid_utf8(line);
  // A stray byte (in a reason, say) must not turn a stop into "malformed JSON".
  json req = out.repaired ? json::parse(repair_utf8(line), nullptr, false) : json::parse(line, nullptr, false);
  if (req.is_discarded()) {
    out.error = "malformed JSON";
    return out;
  }
  if (!req.is_object()) {
    out.error = "a request is a JSON object";
    return out;
  }
  const auto cmd_it = req.find("cmd");
  if (cmd_it == req.end() || !cmd_it->is_string()) {
    out.error = "missing \"cmd\"";
    return out;
  }
  out.cmd = cmd_it->get<std::string>();
  out.request = std::move(req);
  out.result = ControlRequest::Result::kGood;
  return out;
}

json history_reply(HistoryPage page) {
  if (!page.error.empty()) return error_reply("history: " + page.error);
  json result = json::object();
  result["jobs"] = std::move(page.jobs);
  if (page.next_cursor) result["next_cursor"] = *page.next_cursor;
  return {{"ok", true}, {"result", std::move(result)}};
}

void handle_control_line(Cell& cell, const std::string& token, const ControlHooks& hooks, std::string_view line,
                         const std::string& peer, const Reply& reply) {
  const ControlRequest parsed = parse_control_request(line);
  if (parsed.repaired) spdlog::warn("control: request from {} is not valid UTF-8; bad bytes replaced by '?'", peer);
  if (parsed.result == ControlRequest::Result::kBad) return reply(error_reply(parsed.error));
  const json& req = parsed.request;
  const std::string& cmd = parsed.cmd;
  if (cmd == "history") {
    std::string error;
    const auto query = history_query(req, error);
    if (!query) return reply(error_reply(error));
    if (!hooks.history) return reply(error_reply("history: no record reader here"));
    return hooks.history(*query, reply);
  }
  json r = answer_control_request(cell, token, hooks, req, cmd, peer);
  if (changes_cell(cmd)) {
    if (r.value("ok", false))
      spdlog::info("control: {} from {}: ok", cmd, peer);
    else
      spdlog::warn("control: {} from {}: refused: {}", cmd, peer, r.value("error", std::string()));
  }
  reply(std::move(r));
}

json handle_control_request(Cell& cell, const std::string& token, std::string_view line, const std::string& peer) {
  json out;
  handle_control_line(cell, token, ControlHooks{}, line, peer,
                      Reply([&out](std::string text) { out = json::parse(text, nullptr, false); }));
  return out;
}

}  // namespace hbeam::daemon
