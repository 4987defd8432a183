#include "hbeam/daemon/daemon_config.hpp"

#include "hbeam/daemon/detail/unique_fd.hpp"
#include "hbeam/daemon/realtime.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string_view>

#include "hbeam/clients/arg_walker.hpp"
#include "hbeam/sparkplug/topic.hpp"
#include "hbeam/station/station_config.hpp"

namespace hbeam::daemon {
namespace {

using nlohmann::json;

std::string key_error(const std::string& key, const std::string& what) { return "config: " + key + ": " + what; }

// controller: a rule's name, "model", or else a model file (which then sets model too).
void apply_controller(DaemonConfig& c, const std::string& value) {
  if (value.empty()) throw ConfigError("controller: empty (fixed, lowest-first, planner, model or a model file)");
  if (value == "fixed" || value == "lowest-first" || value == "planner" || value == "model") {
    c.controller = value;
  } else {
    c.controller = "model";
    c.model = value;
  }
}

template <class T>
T get_number(const json& j, const std::string& key) {
  if (!j.is_number()) throw ConfigError(key_error(key, "expected a number"));
  if constexpr (std::is_integral_v<T>) {
    if (!j.is_number_integer() && !j.is_number_unsigned()) throw ConfigError(key_error(key, "expected an integer"));
    if constexpr (std::is_unsigned_v<T>) {
      // Compared as unsigned: T's maximum may not fit an int64 (size_t).
      if (!j.is_number_unsigned() && j.get<std::int64_t>() < 0) throw ConfigError(key_error(key, "out of range"));
      const auto u = j.get<std::uint64_t>();
      if (u > static_cast<std::uint64_t>(std::numeric_limits<T>::max()))
        throw ConfigError(key_error(key, "out of range"));
      return static_cast<T>(u);
    } else {
      const auto v = j.get<std::int64_t>();
      if (v < static_cast<std::int64_t>(std::numeric_limits<T>::min()) ||
          v > static_cast<std::int64_t>(std::numeric_limits<T>::max()))
        throw ConfigError(key_error(key, "out of range"));
      return static_cast<T>(v);
    }
  } else {
    return j.get<T>();
  }
}

std::string get_string(const json& j, const std::string& key) {
  if (!j.is_string()) throw ConfigError(key_error(key, "expected a string"));
  return j.get<std::string>();
}

bool get_bool(const json& j, const std::string& key) {
  if (!j.is_boolean()) throw ConfigError(key_error(key, "expected true or false"));
  return j.get<bool>();
}

std::chrono::milliseconds get_ms(const json& j, const std::string& key) {
  const auto v = get_number<std::int64_t>(j, key);
  if (v <= 0) throw ConfigError(key_error(key, "must be > 0 ms"));
  return std::chrono::milliseconds(v);
}

void apply_station(StationAddress& s, const json& j, const std::string& key) {
  if (!j.is_object()) throw ConfigError(key_error(key, "expected an object"));
  for (const auto& [k, v] : j.items()) {
    const std::string sub = key + "." + k;
    if (k == "host") {
      s.host = get_string(v, sub);
    } else if (k == "port") {
      s.port = get_number<std::uint16_t>(v, sub);
    } else if (k == "id") {
      s.id = get_number<std::uint8_t>(v, sub);
    } else {
      throw ConfigError(key_error(sub, "unknown key"));
    }
  }
}

void apply_mqtt(MqttConfig& m, const json& j) {
  if (!j.is_object()) throw ConfigError(key_error("mqtt", "expected an object"));
  for (const auto& [k, v] : j.items()) {
    const std::string key = "mqtt." + k;
    if (k == "broker") {
      m.broker = get_string(v, key);
    } else if (k == "client_id") {
      m.client_id = get_string(v, key);
    } else if (k == "group") {
      m.group = get_string(v, key);
    } else if (k == "node") {
      m.node = get_string(v, key);
    } else if (k == "keepalive_s") {
      m.keepalive_s = get_number<int>(v, key);
    } else if (k == "credentials_file") {
      m.credentials_file = get_string(v, key);
    } else if (k == "tls_ca_file") {
      m.tls_ca_file = get_string(v, key);
    } else if (k == "tls_cert_file") {
      m.tls_cert_file = get_string(v, key);
    } else if (k == "tls_key_file") {
      m.tls_key_file = get_string(v, key);
    } else if (k == "sample_hz") {
      m.sample_hz = get_number<double>(v, key);
    } else if (k == "min_interval_ms") {
      m.min_interval = get_ms(v, key);
    } else if (k == "queue_max") {
      m.queue_max = get_number<std::size_t>(v, key);
    } else if (k == "backoff_min_ms") {
      m.backoff_min = get_ms(v, key);
    } else if (k == "backoff_max_ms") {
      m.backoff_max = get_ms(v, key);
    } else if (k == "connect_timeout_ms") {
      m.connect_timeout = get_ms(v, key);
    } else if (k == "primary_host") {
      m.primary_host = get_string(v, key);
    } else {
      throw ConfigError(key_error(key, "unknown key"));
    }
  }
}

}  // namespace

DaemonConfig::DaemonConfig() {
  const std::array<const char*, sim::kAgentCount> names{"G", "W1", "W2", "W3", "W4"};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    stations[i].name = names[i];
    stations[i].role = i == sim::kGripper ? protocol::StationRole::kGripper : protocol::StationRole::kWelder;
    stations[i].id = static_cast<std::uint8_t>(i);
    stations[i].port = static_cast<std::uint16_t>(7500 + i);
  }
}

DaemonConfig DaemonConfig::from_json(const json& j) {
  if (!j.is_object()) throw ConfigError("config: expected a JSON object");
  DaemonConfig c;
  for (const auto& [k, v] : j.items()) {
    if (k == "stations") {
      if (!v.is_object()) throw ConfigError(key_error(k, "expected an object keyed G, W1..W4"));
      for (const auto& [name, sj] : v.items()) {
        bool found = false;
        for (auto& s : c.stations) {
          if (s.name == name) {
            apply_station(s, sj, "stations." + name);
            found = true;
          }
        }
        if (!found) throw ConfigError(key_error("stations." + name, "unknown station (G, W1..W4)"));
      }
    } else if (k == "emulate") {
      c.emulate = get_bool(v, k);
    } else if (k == "mqtt") {
      apply_mqtt(c.mqtt, v);
    } else if (k == "time_scale") {
      c.time_scale = get_number<double>(v, k);
    } else if (k == "model") {
      c.model = get_string(v, k);
    } else if (k == "controller") {
      apply_controller(c, get_string(v, k));
    } else if (k == "lookahead") {
      c.lookahead = get_bool(v, k);
    } else if (k == "realtime_priority") {
      c.realtime_priority = get_number<int>(v, k);
    } else if (k == "bind") {
      c.bind = get_string(v, k);
    } else if (k == "status_port") {
      c.status_port = get_number<std::uint16_t>(v, k);
    } else if (k == "twin_port") {
      c.twin_port = get_number<std::uint16_t>(v, k);
    } else if (k == "db") {
      c.db = get_string(v, k);
    } else if (k == "db_full_sync") {
      c.db_full_sync = get_bool(v, k);
    } else if (k == "token_file") {
      c.token_file = get_string(v, k);
    } else if (k == "cell") {
      try {
        c.cell = sim::CellParams::from_json(v);
      } catch (const sim::ConfigError& e) {
        throw ConfigError(std::string("config: cell: ") + e.what());
      }
    } else if (k == "connect_timeout_ms") {
      c.connect_timeout = get_ms(v, k);
    } else if (k == "request_timeout_ms") {
      c.request_timeout = get_ms(v, k);
    } else if (k == "backoff_min_ms") {
      c.backoff_min = get_ms(v, k);
    } else if (k == "backoff_max_ms") {
      c.backoff_max = get_ms(v, k);
    } else if (k == "client_idle_timeout_ms") {
      c.client_idle_timeout = get_ms(v, k);
    } else if (k == "client_write_timeout_ms") {
      c.client_write_timeout = get_ms(v, k);
    } else if (k == "client_line_timeout_ms") {
      c.client_line_timeout = get_ms(v, k);
    } else if (k == "max_line") {
      c.max_line = get_number<std::size_t>(v, k);
    } else if (k == "max_clients") {
      c.max_clients = get_number<std::size_t>(v, k);
    } else if (k == "telemetry_hz") {
      c.telemetry_hz = get_number<double>(v, k);
    } else if (k == "twin_max_clients") {
      c.twin_max_clients = get_number<std::size_t>(v, k);
    } else if (k == "web_port") {
      c.web_port = get_number<std::uint16_t>(v, k);
    } else if (k == "web_root") {
      c.web_root = get_string(v, k);
    } else if (k == "web_allowed_origins") {
      if (!v.is_array()) throw ConfigError(key_error(k, "expected an array of strings"));
      c.web_allowed_origins.clear();
      for (std::size_t i = 0; i < v.size(); ++i)
        c.web_allowed_origins.push_back(get_string(v[i], k + "[" + std::to_string(i) + "]"));
    } else if (k == "web_max_clients") {
      c.web_max_clients = get_number<std::size_t>(v, k);
    } else if (k == "web_hosts") {
      if (!v.is_array()) throw ConfigError(key_error(k, "expected an array of host names"));
      c.web_hosts.clear();
      for (std::size_t i = 0; i < v.size(); ++i) c.web_hosts.push_back(get_string(v[i], k + "[" + std::to_string(i) + "]"));
    } else if (k == "twin_remote_alerts") {
      c.twin_remote_alerts = get_bool(v, k);
    } else {
      throw ConfigError(key_error(k, "unknown key"));
    }
  }
  return c;
}

DaemonConfig DaemonConfig::from_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError("config: cannot read '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  const json j = json::parse(ss.str(), nullptr, false);
  if (j.is_discarded()) throw ConfigError("config: '" + path + "' is not valid JSON");
  try {
    return from_json(j);
  } catch (const ConfigError& e) {
    throw ConfigError(path + ": " + e.what());
  }
}

void DaemonConfig::validate() const {
  if (!(time_scale > 0.0) || time_scale > station::kMaxTimeScale)
    throw ConfigError("time_scale: must be in (0, " + std::to_string(station::kMaxTimeScale) + "]");
  try {
    cell.validate();
  } catch (const sim::ConfigError& e) {
    throw ConfigError(std::string("cell: ") + e.what());
  }
  if (controller == "model" && model.empty()) throw ConfigError("controller: 'model' needs a model file (model)");
  for (const auto& s : stations) {
    if (s.host.empty()) throw ConfigError("stations." + s.name + ".host: empty");
    if (!emulate && s.port == 0) throw ConfigError("stations." + s.name + ".port: 0 needs --emulate");
    if (s.id == protocol::kAnyStation) throw ConfigError("stations." + s.name + ".id: 255 is reserved");
  }
  if (realtime_priority < 0 || realtime_priority > kMaxRealtimePriority)
    throw ConfigError("realtime_priority: must be 0 (off) or 1.." + std::to_string(kMaxRealtimePriority));
  if (backoff_min > backoff_max) throw ConfigError("backoff_min_ms: larger than backoff_max_ms");
  if (max_line < 256) throw ConfigError("max_line: must be at least 256");
  if (max_clients == 0) throw ConfigError("max_clients: must be at least 1");
  if (!(telemetry_hz > 0.0) || telemetry_hz > 1000.0) throw ConfigError("telemetry_hz: must be in (0, 1000]");
  if (twin_max_clients == 0) throw ConfigError("twin_max_clients: must be at least 1");
  if (web_max_clients == 0) throw ConfigError("web_max_clients: must be at least 1");
  for (const auto& o : web_allowed_origins) {
    if (o.rfind("http://", 0) != 0 && o.rfind("https://", 0) != 0)
      throw ConfigError("web_allowed_origins: '" + o + "' is not an origin (http://host[:port])");
  }
  for (const auto& h : web_hosts) {
    if (h.empty() || h.find_first_of(" \t/@?#") != std::string::npos)
      throw ConfigError("web_hosts: '" + h + "' is not a host name (name or name:port)");
  }
  if (db.empty()) throw ConfigError("db: empty path");
  if (token_file.empty()) throw ConfigError("token_file: empty path");
  if (mqtt.enabled()) {
    (void)parse_broker(mqtt.broker, "mqtt.broker");
    if (!sparkplug::valid_id(mqtt.group))
      throw ConfigError("mqtt.group: '" + mqtt.group + "' is not a Sparkplug id (1-128 bytes, no '/', '+', '#')");
    if (!sparkplug::valid_id(mqtt.node))
      throw ConfigError("mqtt.node: '" + mqtt.node + "' is not a Sparkplug id (1-128 bytes, no '/', '+', '#')");
    if (mqtt.client_id.size() > 256) throw ConfigError("mqtt.client_id: longer than 256 bytes");
    if (!mqtt.primary_host.empty() && !sparkplug::valid_id(mqtt.primary_host))
      throw ConfigError("mqtt.primary_host: '" + mqtt.primary_host + "' is not a Sparkplug id (1-128 bytes, no '/', '+', '#')");
  }
  if (mqtt.keepalive_s < 5 || mqtt.keepalive_s > 3600) throw ConfigError("mqtt.keepalive_s: must be 5..3600");
  if (!(mqtt.sample_hz > 0.0) || mqtt.sample_hz > 100.0) throw ConfigError("mqtt.sample_hz: must be in (0, 100]");
  if (mqtt.queue_max == 0) throw ConfigError("mqtt.queue_max: must be at least 1");
  if (mqtt.backoff_min > mqtt.backoff_max) throw ConfigError("mqtt.backoff_min_ms: larger than mqtt.backoff_max_ms");
  if (mqtt.tls_cert_file.empty() != mqtt.tls_key_file.empty())
    throw ConfigError("mqtt.tls_cert_file: a client certificate needs its key (mqtt.tls_key_file) and the other way round");
  if (!mqtt.tls_cert_file.empty() && mqtt.tls_ca_file.empty())
    throw ConfigError("mqtt.tls_cert_file: needs mqtt.tls_ca_file (TLS)");
}

BrokerAddress parse_broker(const std::string& text, const std::string& what) {
  const std::size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size())
    throw ConfigError(what + ": expected HOST:PORT, got '" + text + "'");
  BrokerAddress b;
  b.host = text.substr(0, colon);
  if (b.host.size() > 2 && b.host.front() == '[' && b.host.back() == ']') b.host = b.host.substr(1, b.host.size() - 2);
  const std::string_view port(text.data() + colon + 1, text.size() - colon - 1);
  unsigned value = 0;
  const auto [end, ec] = std::from_chars(port.data(), port.data() + port.size(), value);
  if (ec != std::errc() || end != port.data() + port.size() || value == 0 || value > 65535)
    throw ConfigError(what + ": port must be 1..65535, got '" + std::string(port) + "'");
  b.port = static_cast<std::uint16_t>(value);
  return b;
}

// A secret file (the control token, the broker credentials): anyone who can read it can move the
// robots. Opened without following a symlink and checked on the opened descriptor, so the file read is
// the file checked; refused unless a regular file owned by this user (or root) that group and others
// cannot access. Returns its first line without the line end; errors name key.
std::string read_secret_file(const std::string& path, const std::string& key) {
  const int rfd = ::open(path.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC | O_NOCTTY | O_NONBLOCK);
  if (rfd < 0) {
    if (errno == ELOOP) throw ConfigError(key + ": '" + path + "' is a symlink; refused (name the file itself)");
    throw ConfigError(key + ": cannot open '" + path + "': " + std::strerror(errno));
  }
  const detail::UniqueFd closer(rfd);
  struct stat st {};
  if (::fstat(rfd, &st) != 0) throw ConfigError(key + ": cannot stat '" + path + "': " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) throw ConfigError(key + ": '" + path + "' is not a regular file");
  if (st.st_uid != ::geteuid() && st.st_uid != 0)
    throw ConfigError(key + ": '" + path + "' is owned by uid " + std::to_string(st.st_uid) +
                      ", not by this user (uid " + std::to_string(::geteuid()) + ") or root; refused");
  if ((st.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    throw ConfigError(key + ": '" + path + "' is accessible to group or others (mode " + mode + "); chmod 600 it");
  }
  std::string content;
  char buf[512];
  for (;;) {
    const ssize_t n = ::read(rfd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw ConfigError(key + ": cannot read '" + path + "': " + std::strerror(errno));
    if (n == 0 || content.size() > 4096) break;  // a secret is one short line
    content.append(buf, static_cast<std::size_t>(n));
  }
  std::string line = content.substr(0, content.find('\n'));
  while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
  return line;
}

MqttCredentials load_mqtt_credentials(const std::string& path) {
  const std::string line = read_secret_file(path, "mqtt.credentials_file");
  const std::size_t colon = line.find(':');
  if (colon == std::string::npos || colon == 0)
    throw ConfigError("mqtt.credentials_file: '" + path + "' must hold USERNAME:PASSWORD on its first line");
  return MqttCredentials{line.substr(0, colon), line.substr(colon + 1)};
}

std::chrono::nanoseconds DaemonConfig::step_period() const noexcept {
  return std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(cell.dt / time_scale * 1e9)));
}

json DaemonConfig::to_json() const {
  json st = json::object();
  for (const auto& s : stations) st[s.name] = {{"host", s.host}, {"port", s.port}, {"id", s.id}};
  json out = {{"stations", st},
          {"emulate", emulate},
          {"time_scale", time_scale},
          {"model", model},
          {"lookahead", lookahead},
          {"realtime_priority", realtime_priority},
          {"bind", bind},
          {"status_port", status_port},
          {"twin_port", twin_port},
          {"db", db},
          {"db_full_sync", db_full_sync},
          {"token_file", token_file},
          {"cell", cell.to_json()},
          {"connect_timeout_ms", connect_timeout.count()},
          {"request_timeout_ms", request_timeout.count()},
          {"backoff_min_ms", backoff_min.count()},
          {"backoff_max_ms", backoff_max.count()},
          {"client_idle_timeout_ms", client_idle_timeout.count()},
          {"client_write_timeout_ms", client_write_timeout.count()},
          {"client_line_timeout_ms", client_line_timeout.count()},
          {"max_line", max_line},
          {"max_clients", max_clients},
          {"telemetry_hz", telemetry_hz},
          {"twin_max_clients", twin_max_clients},
          {"web_port", web_port},
          {"web_root", web_root},
          {"web_allowed_origins", web_allowed_origins},
          {"web_max_clients", web_max_clients},
          {"web_hosts", web_hosts},
          {"twin_remote_alerts", twin_remote_alerts},
          {"mqtt",
           {{"broker", mqtt.broker},
            {"client_id", mqtt.client_id},
            {"group", mqtt.group},
            {"node", mqtt.node},
            {"keepalive_s", mqtt.keepalive_s},
            {"credentials_file", mqtt.credentials_file},
            {"tls_ca_file", mqtt.tls_ca_file},
            {"tls_cert_file", mqtt.tls_cert_file},
            {"tls_key_file", mqtt.tls_key_file},
            {"sample_hz", mqtt.sample_hz},
            {"min_interval_ms", mqtt.min_interval.count()},
            {"queue_max", mqtt.queue_max},
            {"backoff_min_ms", mqtt.backoff_min.count()},
            {"backoff_max_ms", mqtt.backoff_max.count()},
            {"connect_timeout_ms", mqtt.connect_timeout.count()},
            {"primary_host", mqtt.primary_host}}}};
  if (!controller.empty()) out["controller"] = controller;  // empty: the default, which has no spelling
  return out;
}

const char* usage() noexcept {
  return "usage: hbeamd [--config FILE] [--emulate] [--time-scale K] [--model FILE] [--bind ADDR]\n"
         "              [--controller fixed|lowest-first|planner|MODEL_FILE]\n"
         "              [--status-port P] [--twin-port P] [--web-port P] [--web-root DIR] [--telemetry-hz HZ]\n"
         "              [--db FILE] [--token-file FILE] [--realtime-priority N]\n"
         "              [--mqtt HOST:PORT] [--mqtt-group ID] [--mqtt-node ID] [--mqtt-credentials FILE]\n"
         "  --config FILE      JSON configuration (flags override it)\n"
         "  --emulate          run the five stations in-process on loopback\n"
         "  --time-scale K     station seconds per wall second, (0, 1000]\n"
         "  --model FILE       learned model (falls back to the planner when it cannot be used)\n"
         "  --controller C     scheduler: fixed, lowest-first, planner or a model file (default: the\n"
         "                     model when --model is given, else the planner)\n"
         "  --bind ADDR        address of the status, twin and web servers (default 127.0.0.1)\n"
         "  --status-port P    status/control port (0 = ephemeral; the bound port is logged)\n"
         "  --twin-port P      twin stream port (0 = ephemeral)\n"
         "  --web-port P       web page, /ws, /metrics, /healthz port (default 7402; 0 = ephemeral)\n"
         "  --web-root DIR     the page's files (default: installed share/hbeam/web, else the source tree's)\n"
         "  --telemetry-hz HZ  twin telemetry rate in cell (scaled) time, (0, 1000], default 50\n"
         "  --db FILE          SQLite production record\n"
         "  --token-file FILE  control token (created 0600 when missing)\n"
         "  --realtime-priority N  run the control loop SCHED_FIFO at N (1..49; 0 = off, the default)\n"
         "  --mqtt HOST:PORT   publish the cell as a Sparkplug B edge node on this broker (off by default)\n"
         "  --mqtt-group ID    Sparkplug group id (default hbeam)\n"
         "  --mqtt-node ID     Sparkplug edge node id (default cell)\n"
         "  --mqtt-credentials FILE  USERNAME:PASSWORD for the broker (mode 0600)\n";
}

CommandLine parse_command_line(int argc, const char* const* argv) {
  CommandLine cl;
  try {
    // --config first, so that every other flag overrides the file whatever the order.
    for (clients::ArgWalker args(argc, argv); args.next();) {
      if (args.is("--config")) cl.config = DaemonConfig::from_file(args.value());
    }
    clients::ArgWalker args(argc, argv);
    while (args.next()) {
      if (args.is("--help") || args.is("-h")) {
        cl.help = true;
        return cl;
      }
      if (args.is("--emulate")) {
        cl.config.emulate = true;
      } else if (args.is("--config")) {
        (void)args.value();  // applied above
      } else if (args.is("--time-scale")) {
        cl.config.time_scale = args.number();
      } else if (args.is("--model")) {
        cl.config.model = args.value();
      } else if (args.is("--controller")) {
        apply_controller(cl.config, args.value());
      } else if (args.is("--bind")) {
        cl.config.bind = args.value();
      } else if (args.is("--status-port")) {
        cl.config.status_port = args.whole<std::uint16_t>(0, 65535);
      } else if (args.is("--twin-port")) {
        cl.config.twin_port = args.whole<std::uint16_t>(0, 65535);
      } else if (args.is("--web-port")) {
        cl.config.web_port = args.whole<std::uint16_t>(0, 65535);
      } else if (args.is("--web-root")) {
        cl.config.web_root = args.value();
      } else if (args.is("--telemetry-hz")) {
        cl.config.telemetry_hz = args.number();
      } else if (args.is("--realtime-priority")) {
        cl.config.realtime_priority = args.whole<int>(0, kMaxRealtimePriority);
      } else if (args.is("--db")) {
        cl.config.db = args.value();
      } else if (args.is("--token-file")) {
        cl.config.token_file = args.value();
      } else if (args.is("--mqtt")) {
        cl.config.mqtt.broker = args.value();
        (void)parse_broker(cl.config.mqtt.broker, "--mqtt");
      } else if (args.is("--mqtt-group")) {
        cl.config.mqtt.group = args.value();
      } else if (args.is("--mqtt-node")) {
        cl.config.mqtt.node = args.value();
      } else if (args.is("--mqtt-credentials")) {
        cl.config.mqtt.credentials_file = args.value();
      } else {
        args.unknown();
      }
    }
  } catch (const clients::ArgError& e) {
    throw ConfigError(e.what());
  }
  cl.config.validate();
  return cl;
}

std::string default_web_root() {
  namespace fs = std::filesystem;
  std::error_code ec;
  // Installed: PREFIX/bin/hbeamd next to PREFIX/share/hbeam/web, whatever the prefix (.deb or not).
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path installed = exe.parent_path().parent_path() / "share" / "hbeam" / "web";
    if (fs::is_regular_file(installed / "index.html", ec)) return installed.string();
  }
#ifdef HBEAM_SOURCE_WEB_DIR
  // A build-tree hbeamd: the repository's web/.
  if (fs::is_regular_file(fs::path(HBEAM_SOURCE_WEB_DIR) / "index.html", ec)) return HBEAM_SOURCE_WEB_DIR;
#endif
  return {};
}

std::string load_or_create_token(const std::string& path) {
  const detail::UniqueFd fd(::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600));
  if (fd.get() >= 0) {
    std::random_device rd;
    std::string token;
    constexpr char kHex[] = "0123456789abcdef";
    for (int i = 0; i < 32; ++i) token.push_back(kHex[rd() % 16]);
    const std::string line = token + "\n";
    if (::write(fd.get(), line.data(), line.size()) != static_cast<ssize_t>(line.size()))
      throw ConfigError("token_file: cannot write '" + path + "'");
    return token;
  }
  if (errno != EEXIST)
    throw ConfigError("token_file: cannot create '" + path + "': " + std::strerror(errno));
  std::string token = read_secret_file(path, "token_file");
  if (token.empty()) throw ConfigError("token_file: '" + path + "' is empty");
  if (token.size() < 16) throw ConfigError("token_file: the token in '" + path + "' is shorter than 16 characters");
  return token;
}

}  // namespace hbeam::daemon
