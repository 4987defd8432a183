// libFuzzer harness for the status/control request handler (handle_control_line), the code that
// answers every line a status client sends; history pages come from a RecordReader, synchronously.
//
// A Cell is built once, its stations never connected and its io_context never run, with a record in
// a temporary file; each input is one request line. Checks: the handler never throws or crashes, and
// every reply is an object with a boolean "ok" and, when not ok, a string "error".

#include "hbeam/daemon/cell.hpp"  // first: Asio headers

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

#include "hbeam/daemon/production_record.hpp"
#include "hbeam/daemon/record_reader.hpp"
#include "hbeam/daemon/control_protocol.hpp"

namespace {

namespace d = hbeam::daemon;

struct Fixture {
  boost::asio::io_context io;
  d::DaemonConfig config;
  std::unique_ptr<d::ProductionRecord> record;
  std::unique_ptr<d::Cell> cell;
  std::unique_ptr<d::RecordReader> reader;
  d::ControlHooks hooks;

  Fixture() {
    const auto db = std::filesystem::temp_directory_path() /
                    ("hbeam-control-fuzz-" + std::to_string(::getpid()) + ".db");
    std::filesystem::remove(db);
    config.db = db.string();
    config.db_full_sync = false;
    record = std::make_unique<d::ProductionRecord>(config.db, false);
    std::array<boost::asio::ip::tcp::endpoint, hbeam::sim::kAgentCount> endpoints{};
    for (auto& e : endpoints) e = {boost::asio::ip::make_address_v4("127.0.0.1"), 9};
    cell = std::make_unique<d::Cell>(io, config, endpoints, *record);
    reader = std::make_unique<d::RecordReader>(config.db);
    hooks.history = [this](const d::HistoryQuery& q, const d::Reply& reply) { reply(d::history_reply(reader->history(q))); };
  }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static Fixture fixture;
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  nlohmann::json reply;
  int replies = 0;
  d::handle_control_line(*fixture.cell, "fuzz-token", fixture.hooks, line, "fuzz", d::Reply([&](std::string text) {
    reply = nlohmann::json::parse(text, nullptr, false);
    ++replies;
  }));
  if (replies != 1) __builtin_trap();
  if (!reply.is_object()) __builtin_trap();
  const auto ok = reply.find("ok");
  if (ok == reply.end() || !ok->is_boolean()) __builtin_trap();
  if (!ok->get<bool>()) {
    const auto error = reply.find("error");
    if (error == reply.end() || !error->is_string()) __builtin_trap();
  }
  return 0;
}
