#include "hbeam/daemon/mqtt_edge_node.hpp"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <filesystem>
#include <system_error>

#include "hbeam/daemon/cell.hpp"
#include "hbeam/daemon/detail/unique_fd.hpp"
#include "hbeam/daemon/production_record.hpp"
#include "hbeam/sparkplug/host_view.hpp"

namespace hbeam::daemon {

using nlohmann::json;
namespace sp = hbeam::sparkplug;

namespace {

// Ids remembered for idempotency: a duplicate within the last this many commands is answered again,
// not run again.
constexpr std::size_t kRememberedCommands = 1024;
// Answers waiting for the MQTT thread (a burst of commands; they are one per command).
constexpr std::size_t kMaxAnswers = 256;

mqtt::Message to_mqtt(sp::OutMessage m) { return mqtt::Message{std::move(m.topic), std::move(m.payload), m.qos, m.retain}; }

const std::string* string_at(const json& j, const char* key) {
  if (!j.is_object()) return nullptr;
  const auto it = j.find(key);
  return it != j.end() && it->is_string() ? &it->get_ref<const std::string&>() : nullptr;
}

std::string errno_text() { return std::error_code(errno, std::generic_category()).message(); }

std::int64_t integer_at(const json& j, const char* key) {
  if (!j.is_object()) return 0;
  const auto it = j.find(key);
  return it != j.end() && it->is_number_integer() ? it->get<std::int64_t>() : 0;
}

}  // namespace

void fill_cell_sample(const Cell& cell, sp::CellSample& s) {
  s.state.set(to_string(cell.mode()));
  s.fault.set("");
  if (const std::string* code = string_at(cell.fault(), "code")) {
    s.fault.set(*code);
    if (const std::string* message = string_at(cell.fault(), "message")) {
      s.fault.append(": ");
      s.fault.append(*message);
    }
  }
  s.controller.set(cell.controller_name());
  const Cell::JobProgress p = cell.job_progress();
  s.job_id = p.id;
  s.plates_done = p.plates_done;
  s.plates_total = p.plates_total;
  s.steps = p.steps;
  s.lb_steps = p.lb_steps;
  s.predicted_steps = p.predicted_steps;
  s.eta_s = p.eta_s;
  const json& last = cell.last_job();
  s.last_job_id = integer_at(last, "id");
  const std::string* outcome = string_at(last, "status");
  s.last_job_outcome.set(outcome != nullptr ? std::string_view(*outcome) : std::string_view());
  s.last_job_makespan = integer_at(last, "makespan_steps");
  const auto robots = cell.robots();
  for (std::size_t i = 0; i < robots.size() && i < s.robots.size(); ++i) {
    sp::RobotSample& r = s.robots[i];
    r.link_up = robots[i].link_up;
    r.y = robots[i].y;
    r.target_y = robots[i].target_y;
    for (std::size_t j = 0; j < r.joints.size(); ++j) r.joints[j] = robots[i].joints[j];
    r.state.set(protocol::to_string(robots[i].state));
    r.program.set(protocol::to_string(robots[i].program));
  }
}

std::string bd_seq_file_for(const std::string& db) {
  if (is_memory_record(db)) return {};  // nothing beside a record in memory
  return db + ".bdseq";
}

StoredBdSeq load_bd_seq(const std::string& path) {
  StoredBdSeq out;
  const detail::UniqueFd f(::open(path.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC));
  if (f.get() < 0) {
    if (errno != ENOENT) out.error = "bdSeq file '" + path + "': cannot open: " + errno_text();
    return out;
  }
  struct stat st {};
  if (::fstat(f.get(), &st) != 0 || !S_ISREG(st.st_mode)) {
    out.error = "bdSeq file '" + path + "': not a regular file";
    return out;
  }
  char buf[16];
  const ssize_t n = ::read(f.get(), buf, sizeof buf);
  if (n < 0) {
    out.error = "bdSeq file '" + path + "': cannot read: " + errno_text();
    return out;
  }
  std::string_view text(buf, static_cast<std::size_t>(n));
  if (!text.empty() && text.back() == '\n') text.remove_suffix(1);
  unsigned value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size() || value > 255) {
    out.error = "bdSeq file '" + path + "': corrupt (expected one number 0..255 and a newline, " +
                std::to_string(n) + " bytes)";
    return out;
  }
  out.last = static_cast<std::uint8_t>(value);
  return out;
}

std::string save_bd_seq(const std::string& path, std::uint64_t bd_seq) {
  const std::string tmp = path + ".tmp";
  const std::string text = std::to_string(bd_seq % 256) + "\n";
  {
    const detail::UniqueFd f(::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_NOFOLLOW | O_CLOEXEC, 0600));
    if (f.get() < 0) return "bdSeq file: cannot create '" + tmp + "': " + errno_text();
    if (::write(f.get(), text.data(), text.size()) != static_cast<ssize_t>(text.size()))
      return "bdSeq file: cannot write '" + tmp + "': " + errno_text();
    if (::fsync(f.get()) != 0) return "bdSeq file: cannot fsync '" + tmp + "': " + errno_text();
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = errno_text();
    (void)::unlink(tmp.c_str());
    return "bdSeq file: cannot rename '" + tmp + "' to '" + path + "': " + why;
  }
  // The rename itself is durable once the folder's entry is.
  std::string dir = std::filesystem::path(path).parent_path().string();
  if (dir.empty()) dir = ".";
  const detail::UniqueFd d(::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
  if (d.get() < 0 || ::fsync(d.get()) != 0) return "bdSeq file: cannot fsync the folder '" + dir + "': " + errno_text();
  return {};
}

json plant_command_request(const sp::CellCommand& c, std::string& error) {
  json req = {{"cmd", c.cmd}};
  if (c.cmd == "estop") {
    req["reason"] = c.reason.empty() ? std::string("plant (MQTT)") : c.reason;
    return req;
  }
  req["token"] = c.token;
  if (c.cmd != "job.start") return req;
  const json job = json::parse(c.job_json, nullptr, false);
  if (job.is_discarded() || !job.is_object()) {
    error = "Command/Job Start: expected a JSON object {\"plates\": [...]} or {\"count\": N, \"seed\": S}";
    return nullptr;
  }
  for (const auto& [k, v] : job.items()) {
    if (k != "plates" && k != "count" && k != "seed") {
      error = "Command/Job Start: unknown key '" + k + "' (plates, or count and seed)";
      return nullptr;
    }
    req[k] = v;
  }
  return req;
}

MqttEdgeNode::MqttEdgeNode(const MqttConfig& config, const MqttCredentials& credentials, CommandRunner runner,
                           std::string bd_seq_file)
    : config_(config),
      runner_(std::move(runner)),
      origin_("mqtt " + config.group + "/" + config.node),
      bd_seq_file_(std::move(bd_seq_file)),
      node_(config.group, config.node, sp::cell_schema(), sp::ReportPolicy{config.min_interval}),
      values_(sp::initial_cell_values()) {
  values_.node[sp::kNodeKeepaliveS] = std::int64_t{config.keepalive_s};
  // Sparkplug 3.0: a new process's first session continues the last one's bdSeq, so that a host tells
  // them apart (and a late NDEATH of the old session does not kill the new one).
  if (bd_seq_file_.empty()) {
    spdlog::info("mqtt: the record is in memory: bdSeq is not kept across restarts (starts at 0)");
  } else if (const StoredBdSeq stored = load_bd_seq(bd_seq_file_); stored.last) {
    node_.set_next_bd_seq(*stored.last + 1U);
    spdlog::info("mqtt: last bdSeq {} (from '{}'): this process's first session takes {}", *stored.last,
                 bd_seq_file_, (*stored.last + 1U) % 256);
  } else if (!stored.error.empty()) {
    spdlog::error("mqtt: {}; starting at bdSeq 0 (a host may take this process's first session for the last "
                  "one's until its next reconnect)", stored.error);
  } else {
    spdlog::info("mqtt: no '{}' yet: bdSeq starts at 0", bd_seq_file_);
  }
  const BrokerAddress broker = parse_broker(config.broker, "mqtt.broker");
  mqtt::ClientOptions o;
  o.host = broker.host;
  o.port = broker.port;
  o.client_id = config.client_id.empty() ? "hbeamd-" + config.group + "-" + config.node : config.client_id;
  o.username = credentials.username;
  o.password = credentials.password;
  o.keepalive = std::chrono::seconds(config.keepalive_s);
  o.tls_ca_file = config.tls_ca_file;
  o.tls_cert_file = config.tls_cert_file;
  o.tls_key_file = config.tls_key_file;
  o.connect_timeout = config.connect_timeout;
  o.backoff_min = config.backoff_min;
  o.backoff_max = config.backoff_max;
  o.max_queued = config.queue_max;
  mqtt::Client::Handlers h;
  h.will = [this]() -> std::optional<mqtt::Message> {
    auto will = to_mqtt(node_.begin_session());
    bd_seq_ = node_.bd_seq();
    keep_bd_seq();  // before the CONNECT: a crash after it must not reuse this bdSeq
    return will;
  };
  h.connected = [this] { on_connected(); };
  h.disconnected = [this](const std::string& why) {
    node_.session_lost();
    birth_due_ = false;
    spdlog::warn("mqtt: {}/{} on {}: {}; reconnecting with back-off", config_.group, config_.node, config_.broker, why);
  };
  h.message = [this](const mqtt::Message& m) { on_message(m); };
  h.wake = [this] { on_wake(); };
  client_ = std::make_unique<mqtt::Client>(std::move(o), std::move(h));
}

MqttEdgeNode::~MqttEdgeNode() { stop(); }

void MqttEdgeNode::start() {
  spdlog::info("mqtt: edge node {}/{} on {} (keepalive {} s)", config_.group, config_.node, config_.broker,
               config_.keepalive_s);
  client_->start();
}

void MqttEdgeNode::stop() {
  if (!client_) return;
  // The death certificate of this session, published before a clean disconnect (the will is not sent then).
  client_->stop([this]() -> std::optional<mqtt::Message> { return to_mqtt(node_.death()); });
}

void MqttEdgeNode::offer(const sp::CellSample& sample) noexcept {
  {
    std::lock_guard lock(slot_mutex_);
    slot_ = sample;
    slot_fresh_ = true;
  }
  client_->notify();
}

void MqttEdgeNode::keep_bd_seq() {
  if (bd_seq_file_.empty()) return;
  std::string error = save_bd_seq(bd_seq_file_, node_.bd_seq());
  if (error.empty()) {
    if (!bd_seq_save_error_.empty()) spdlog::info("mqtt: bdSeq {} kept in '{}' again", node_.bd_seq(), bd_seq_file_);
  } else {
    bd_seq_save_failures_.fetch_add(1, std::memory_order_relaxed);
    if (error != bd_seq_save_error_)
      spdlog::error("mqtt: {}; the edge node goes on, but after a restart bdSeq may repeat this process's", error);
  }
  bd_seq_save_error_ = std::move(error);
}

void MqttEdgeNode::on_connected() {
  for (const std::string& topic : node_.command_topics()) (void)client_->subscribe(topic, 1);
  if (!config_.primary_host.empty()) (void)client_->subscribe(sp::state_topic(config_.primary_host), 1);
  birth_due_ = true;
  spdlog::info("mqtt: {}/{} connected to {}, bdSeq {}", config_.group, config_.node, config_.broker, node_.bd_seq());
}

void MqttEdgeNode::publish_all(std::vector<sp::OutMessage> messages) {
  for (auto& m : messages) (void)client_->publish(to_mqtt(std::move(m)));
}

void MqttEdgeNode::publish_birth() {
  values_.node[sp::kNodeUptimeS] =
      std::int64_t{std::chrono::duration_cast<std::chrono::seconds>(std::chrono::steady_clock::now() - started_).count()};
  heartbeat_at_ = std::chrono::steady_clock::now();
  publish_all(node_.birth(values_, sp::now_ms()));
  births_.fetch_add(1, std::memory_order_relaxed);
  birth_due_ = false;
}

void MqttEdgeNode::on_wake() {
  bool fresh = false;
  {
    // Only the copy under the lock: the loop thread never waits for more than that.
    std::lock_guard lock(slot_mutex_);
    if (slot_fresh_) {
      taken_ = slot_;
      slot_fresh_ = false;
      fresh = true;
    }
  }
  if (fresh) sp::fill_values(taken_, values_);
  have_sample_ = have_sample_ || fresh;
  std::deque<Answer> answers;
  {
    std::lock_guard lock(answers_mutex_);
    answers.swap(answers_);
  }
  for (const Answer& a : answers) answer(a.id, a.outcome);
  if (!client_->counters().connected || !have_sample_) return;
  // The first birth waits for a sample, so that it carries the cell's values.
  if (birth_due_) {
    publish_birth();
  } else if (fresh && node_.born()) {
    publish_all(node_.report(values_, sp::now_ms(), std::chrono::steady_clock::now()));
  }
  // The heartbeat: an idle cell reports nothing by exception, so once a keepalive it says it is alive;
  // a host that hears nothing for 1.5 keepalives may call it dead before the broker's will comes.
  const auto now = std::chrono::steady_clock::now();
  if (node_.born() && now - heartbeat_at_ >= std::chrono::seconds(config_.keepalive_s)) {
    heartbeat_at_ = now;
    values_.node[sp::kNodeUptimeS] = std::int64_t{std::chrono::duration_cast<std::chrono::seconds>(now - started_).count()};
    if (auto m = node_.report_now(values_, {sp::kNodeUptimeS}, sp::now_ms())) (void)client_->publish(to_mqtt(std::move(*m)));
  }
}

void MqttEdgeNode::remember(const std::string& id, Outcome outcome) {
  if (id.empty()) return;
  const auto [it, inserted] = commands_.insert_or_assign(id, std::move(outcome));
  if (inserted) {
    command_order_.push_back(id);
    if (command_order_.size() > kRememberedCommands) {
      commands_.erase(command_order_.front());
      command_order_.pop_front();
    }
  }
}

void MqttEdgeNode::answer(const std::string& id, const Outcome& outcome) {
  remember(id, outcome);
  values_.node[sp::kCommandId] = id;
  values_.node[sp::kCommandResult] = outcome.result;
  values_.node[sp::kCommandOk] = outcome.ok;
  values_.node[sp::kCommandReply] = outcome.reply;
  // Not born (the session is down): the next birth carries it.
  if (auto m = node_.report_now(values_, {sp::kCommandId, sp::kCommandResult, sp::kCommandOk, sp::kCommandReply},
                                sp::now_ms()))
    (void)client_->publish(to_mqtt(std::move(*m)));
}

void MqttEdgeNode::refuse(const std::string& id, const std::string& why, const std::string& what) {
  commands_refused_.fetch_add(1, std::memory_order_relaxed);
  spdlog::warn("control: {} from {} (command {}): refused: {}", what.empty() ? "command" : what, origin_,
               id.empty() ? "without id" : id, why);
  answer(id, Outcome{true, false, why, "null"});
}

void MqttEdgeNode::on_message(const mqtt::Message& m) {
  if (!config_.primary_host.empty() && m.topic == sp::state_topic(config_.primary_host)) {
    // The primary host came online (its retained STATE, or a new one): it needs our births.
    if (sp::parse_state(m.payload).value_or(false) && node_.born()) {
      spdlog::info("mqtt: {}/{}: primary host {} online; rebirth", config_.group, config_.node, config_.primary_host);
      publish_birth();
    }
    return;
  }
  commands_received_.fetch_add(1, std::memory_order_relaxed);
  std::string error;
  const auto received = node_.read_command(m.topic, m.payload, error);
  if (!received) return refuse("", error, "");
  if (!received->device.empty()) return on_device_command(*received);
  if (received->rebirth) {
    spdlog::info("mqtt: {}/{}: rebirth requested", config_.group, config_.node);
    if (node_.born()) publish_birth();
  }
  if (received->metrics.empty()) return;
  const auto command = sp::read_cell_command(received->metrics, error);
  if (!command) return refuse("", error, "");
  const std::string& id = command->id;
  // A retained command would run again at every restart and reconnect: never carried out.
  if (m.retain) return refuse(id, "a retained command is not carried out (publish commands with retain off)", command->cmd);
  if (id.empty() && command->cmd != "estop")
    return refuse(id, "Command/Id is required (a unique id makes a repeated command harmless)", command->cmd);
  if (!id.empty()) {
    if (const auto it = commands_.find(id); it != commands_.end()) {
      commands_duplicate_.fetch_add(1, std::memory_order_relaxed);
      spdlog::info("control: {} from {} (command {}): a duplicate; {}", command->cmd, origin_, id,
                   it->second.done ? "answered again, not run" : "the first is still running");
      if (it->second.done) answer(id, it->second);
      return;
    }
  }
  json request = plant_command_request(*command, error);
  if (request.is_null()) return refuse(id, error, command->cmd);
  remember(id, Outcome{});
  sp::CellCommand c = *command;
  runner_(c, origin_ + " command " + (id.empty() ? std::string("without id") : id),
          [this, id](json reply) {
            Outcome o;
            o.done = true;
            o.ok = reply.value("ok", false);
            o.result = o.ok ? std::string("ok") : reply.value("error", std::string("refused"));
            const auto it = reply.find("result");
            o.reply = it != reply.end() ? it->dump() : std::string("null");
            {
              std::lock_guard lock(answers_mutex_);
              if (answers_.size() >= kMaxAnswers) answers_.pop_front();
              answers_.push_back(Answer{id, std::move(o)});
            }
            client_->notify();
          });
}

void MqttEdgeNode::on_device_command(const sp::ReceivedCommand& received) {
  const std::string& device = received.device;
  if (received.rebirth) {
    device_rebirths_.fetch_add(1, std::memory_order_relaxed);
    if (auto m = node_.rebirth_device(values_, device, sp::now_ms())) {
      spdlog::info("mqtt: {}/{}: rebirth of device {} requested; DBIRTH", config_.group, config_.node, device);
      (void)client_->publish(to_mqtt(std::move(*m)));
    } else {
      spdlog::info("mqtt: {}/{}: rebirth of device {} requested; none while it is offline or the node unborn",
                   config_.group, config_.node, device);
    }
  }
  if (received.metrics.empty()) return;
  // A robot moves only as the cell's scheduler commands it: a write to a device metric is refused,
  // never acted on. Its Command/Id, when given, names the answer.
  std::string id;
  std::string names;
  for (const sp::Metric& m : received.metrics) {
    if (const auto* s = std::get_if<std::string>(&m.value); s != nullptr && m.name == sp::cell_metric_name(sp::kCmdId)) {
      id = *s;
      continue;
    }
    names += (names.empty() ? "'" : ", '") + m.name + "'";
  }
  device_commands_refused_.fetch_add(1, std::memory_order_relaxed);
  refuse(id,
         "device " + device + " is read-only" + (names.empty() ? std::string() : " (DCMD writing " + names + ")") +
             ": robot motion is commanded by the cell's scheduler only; plant commands go to the edge node (NCMD)",
         "DCMD " + device);
}

json MqttEdgeNode::metrics() const {
  const mqtt::ClientCounters c = client_->counters();
  return {{"connected", c.connected},
          {"connects", c.connects},
          {"connect_failures", c.connect_failures},
          {"disconnects", c.disconnects},
          {"published", c.published},
          {"dropped", c.dropped},
          {"received", c.received},
          {"births", births_.load()},
          {"bd_seq", bd_seq_.load()},
          {"bd_seq_save_failures", bd_seq_save_failures_.load()},
          {"commands", commands_received_.load()},
          {"commands_refused", commands_refused_.load()},
          {"commands_duplicate", commands_duplicate_.load()},
          {"device_commands_refused", device_commands_refused_.load()},
          {"device_rebirths", device_rebirths_.load()}};
}

}  // namespace hbeam::daemon
