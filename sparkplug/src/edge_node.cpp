#include "hbeam/sparkplug/edge_node.hpp"

#include <cmath>
#include <set>
#include <stdexcept>

namespace hbeam::sparkplug {
namespace {

Metric data_metric(std::uint64_t alias, const MetricDef& def, const MetricValue& value, std::uint64_t ts) {
  Metric m;
  m.alias = alias;
  m.timestamp = ts;
  m.datatype = def.type;
  m.datatype_on_wire = false;
  m.value = value;
  return m;
}

Metric birth_metric(std::uint64_t alias, const MetricDef& def, const MetricValue& value, std::uint64_t ts) {
  Metric m = data_metric(alias, def, value, ts);
  m.name = def.name;
  m.datatype_on_wire = true;
  return m;
}

template <class T>
const T* as(const MetricValue& v) {
  return std::get_if<T>(&v);
}

}  // namespace

bool changed(const MetricValue& a, const MetricValue& b, double deadband) noexcept {
  if (a.index() != b.index()) return true;
  if (const auto* x = as<double>(a)) {
    const double y = std::get<double>(b);
    if (std::isnan(*x) || std::isnan(y)) return std::isnan(*x) != std::isnan(y);
    return deadband > 0.0 ? std::fabs(*x - y) > deadband : *x != y;
  }
  if (const auto* x = as<std::int64_t>(a)) {
    const std::int64_t y = std::get<std::int64_t>(b);
    return deadband > 0.0 ? std::fabs(static_cast<double>(*x) - static_cast<double>(y)) > deadband : *x != y;
  }
  return a != b;
}

EdgeNode::EdgeNode(std::string group, std::string node, NodeSchema schema, ReportPolicy policy)
    : group_(std::move(group)), node_(std::move(node)), schema_(std::move(schema)), policy_(policy) {
  if (!valid_id(group_)) throw std::invalid_argument("sparkplug: bad group id '" + group_ + "'");
  if (!valid_id(node_)) throw std::invalid_argument("sparkplug: bad edge node id '" + node_ + "'");
  std::set<std::string, std::less<>> names{std::string(kBdSeqMetric), std::string(kRebirthMetric)};
  for (const auto& m : schema_.node)
    if (m.name.empty() || !names.insert(m.name).second)
      throw std::invalid_argument("sparkplug: node metric name '" + m.name + "' empty or repeated");
  std::set<std::string, std::less<>> devices;
  for (const auto& d : schema_.devices) {
    if (!valid_id(d.id) || !devices.insert(d.id).second)
      throw std::invalid_argument("sparkplug: device id '" + d.id + "' bad or repeated");
    std::set<std::string, std::less<>> dn{std::string(kDeviceRebirthMetric)};
    for (const auto& m : d.metrics)
      if (m.name.empty() || !dn.insert(m.name).second)
        throw std::invalid_argument("sparkplug: device " + d.id + " metric '" + m.name + "' empty or repeated");
  }
  rebirth_alias_ = 1;
  node_alias0_ = 2;
  std::uint64_t next = node_alias0_ + schema_.node.size();
  for (const auto& d : schema_.devices) {
    device_alias0_.push_back(next);
    next += d.metrics.size();
  }
  device_rebirth_alias0_ = next;
  device_state_.resize(schema_.devices.size());
  device_born_.assign(schema_.devices.size(), false);
}

void EdgeNode::check_values(const NodeValues& v) const {
  bool ok = v.node.size() == schema_.node.size() && v.devices.size() == schema_.devices.size() &&
            v.device_online.size() == schema_.devices.size();
  for (std::size_t d = 0; ok && d < v.devices.size(); ++d) ok = v.devices[d].size() == schema_.devices[d].metrics.size();
  if (!ok) throw std::invalid_argument("sparkplug: values do not match the schema");
}

OutMessage EdgeNode::make(MessageType type, std::string_view device, Payload payload, int qos) {
  if (type != MessageType::kNDeath) payload.seq = seq_.take();
  return OutMessage{make_topic(type, group_, node_, device), encode(payload), qos, false};
}

OutMessage EdgeNode::begin_session() {
  bd_seq_ = next_bd_seq_;
  next_bd_seq_ = static_cast<std::uint8_t>(bd_seq_ + 1);
  session_started_ = true;
  born_ = false;
  return death();
}

OutMessage EdgeNode::death() const {
  Payload p;
  p.timestamp = now_ms();
  Metric bd;
  bd.name = std::string(kBdSeqMetric);
  bd.datatype = DataType::kInt64;
  bd.value = static_cast<std::int64_t>(bd_seq_);
  p.metrics.push_back(std::move(bd));
  return OutMessage{make_topic(MessageType::kNDeath, group_, node_), encode(p), 1, false};
}

OutMessage EdgeNode::device_birth(std::size_t d, const std::vector<MetricValue>& values, std::uint64_t ts) {
  Payload p;
  p.timestamp = ts;
  const auto& defs = schema_.devices[d].metrics;
  for (std::size_t i = 0; i < defs.size(); ++i) p.metrics.push_back(birth_metric(device_alias(d, i), defs[i], values[i], ts));
  p.metrics.push_back(birth_metric(device_rebirth_alias(d),
                                   MetricDef{std::string(kDeviceRebirthMetric), DataType::kBoolean, 0, false}, false, ts));
  device_state_[d].last = values;
  device_born_[d] = true;
  return make(MessageType::kDBirth, schema_.devices[d].id, std::move(p));
}

std::vector<OutMessage> EdgeNode::birth(const NodeValues& values, std::uint64_t ts) {
  check_values(values);
  if (!session_started_) throw std::logic_error("sparkplug: birth before begin_session");
  seq_.reset();
  std::vector<OutMessage> out;
  Payload p;
  p.timestamp = ts;
  Metric bd;
  bd.name = std::string(kBdSeqMetric);
  bd.timestamp = ts;
  bd.datatype = DataType::kInt64;
  bd.value = static_cast<std::int64_t>(bd_seq_);
  p.metrics.push_back(std::move(bd));
  p.metrics.push_back(birth_metric(rebirth_alias_, MetricDef{std::string(kRebirthMetric), DataType::kBoolean, 0, false},
                                   false, ts));
  for (std::size_t i = 0; i < schema_.node.size(); ++i)
    p.metrics.push_back(birth_metric(node_alias(i), schema_.node[i], values.node[i], ts));
  out.push_back(make(MessageType::kNBirth, {}, std::move(p)));
  node_state_.last = values.node;
  node_state_.last_sent = {};
  for (std::size_t d = 0; d < schema_.devices.size(); ++d) {
    device_born_[d] = false;
    device_state_[d].last_sent = {};
    if (values.device_online[d]) out.push_back(device_birth(d, values.devices[d], ts));
  }
  born_ = true;
  return out;
}

std::optional<Payload> EdgeNode::changes(const std::vector<MetricDef>& defs, std::uint64_t alias0,
                                         const std::vector<MetricValue>& values, TopicState& state,
                                         std::uint64_t ts, std::chrono::steady_clock::time_point now) {
  bool any = false;
  bool urgent = false;
  for (std::size_t i = 0; i < defs.size(); ++i) {
    if (changed(values[i], state.last[i], defs[i].deadband)) {
      any = true;
      urgent = urgent || defs[i].urgent;
    }
  }
  if (!any) return std::nullopt;
  if (!urgent && state.last_sent != std::chrono::steady_clock::time_point{} &&
      now - state.last_sent < policy_.min_interval)
    return std::nullopt;
  Payload p;
  p.timestamp = ts;
  for (std::size_t i = 0; i < defs.size(); ++i) {
    if (!changed(values[i], state.last[i], defs[i].deadband)) continue;
    p.metrics.push_back(data_metric(alias0 + i, defs[i], values[i], ts));
    state.last[i] = values[i];
  }
  state.last_sent = now;
  return p;
}

std::vector<OutMessage> EdgeNode::report(const NodeValues& values, std::uint64_t ts,
                                         std::chrono::steady_clock::time_point now) {
  check_values(values);
  std::vector<OutMessage> out;
  if (!born_) return out;
  if (auto p = changes(schema_.node, node_alias0_, values.node, node_state_, ts, now))
    out.push_back(make(MessageType::kNData, {}, std::move(*p)));
  for (std::size_t d = 0; d < schema_.devices.size(); ++d) {
    const std::string& id = schema_.devices[d].id;
    if (!values.device_online[d]) {
      if (device_born_[d]) {
        device_born_[d] = false;
        Payload p;
        p.timestamp = ts;
        out.push_back(make(MessageType::kDDeath, id, std::move(p)));
      }
      continue;
    }
    if (!device_born_[d]) {
      out.push_back(device_birth(d, values.devices[d], ts));
      device_state_[d].last_sent = now;
      continue;
    }
    if (auto p = changes(schema_.devices[d].metrics, device_alias0_[d], values.devices[d], device_state_[d], ts, now))
      out.push_back(make(MessageType::kDData, id, std::move(*p)));
  }
  return out;
}

std::optional<OutMessage> EdgeNode::rebirth_device(const NodeValues& values, std::string_view device,
                                                   std::uint64_t ts) {
  check_values(values);
  if (!born_) return std::nullopt;
  for (std::size_t d = 0; d < schema_.devices.size(); ++d) {
    if (schema_.devices[d].id != device) continue;
    if (!values.device_online[d] || !device_born_[d]) return std::nullopt;
    return device_birth(d, values.devices[d], ts);
  }
  return std::nullopt;
}

std::optional<OutMessage> EdgeNode::report_now(const NodeValues& values, const std::vector<std::size_t>& which,
                                               std::uint64_t ts) {
  check_values(values);
  if (!born_) return std::nullopt;
  Payload p;
  p.timestamp = ts;
  for (const std::size_t i : which) {
    if (i >= schema_.node.size()) throw std::invalid_argument("sparkplug: report_now: no node metric " + std::to_string(i));
    p.metrics.push_back(data_metric(node_alias(i), schema_.node[i], values.node[i], ts));
    node_state_.last[i] = values.node[i];
  }
  return make(MessageType::kNData, {}, std::move(p));
}

std::optional<ReceivedCommand> EdgeNode::read_command(std::string_view topic, std::string_view payload,
                                                      std::string& error) const {
  const auto t = parse_topic(topic);
  if (!t || (t->type != MessageType::kNCmd && t->type != MessageType::kDCmd) || t->group != group_ ||
      t->node != node_) {
    error = "not a command topic of " + group_ + "/" + node_ + ": '" + std::string(topic) + "'";
    return std::nullopt;
  }
  std::size_t device = schema_.devices.size();
  if (t->type == MessageType::kDCmd) {
    for (std::size_t d = 0; d < schema_.devices.size(); ++d)
      if (schema_.devices[d].id == t->device) device = d;
    if (device == schema_.devices.size()) {
      error = "DCMD for unknown device '" + t->device + "'";
      return std::nullopt;
    }
  }
  DecodeResult decoded = decode(payload);
  if (!decoded.payload) {
    error = decoded.error;
    return std::nullopt;
  }
  ReceivedCommand cmd;
  cmd.device = t->device;
  for (Metric& m : decoded.payload->metrics) {
    if (m.name.empty()) {
      if (!m.alias) {
        error = "a command metric has neither name nor alias";
        return std::nullopt;
      }
      const std::uint64_t a = *m.alias;
      if (device == schema_.devices.size()) {
        if (a == rebirth_alias_) {
          m.name = std::string(kRebirthMetric);
        } else if (a >= node_alias0_ && a < node_alias0_ + schema_.node.size()) {
          m.name = schema_.node[a - node_alias0_].name;
        }
      } else if (a >= device_alias0_[device] && a < device_alias0_[device] + schema_.devices[device].metrics.size()) {
        m.name = schema_.devices[device].metrics[a - device_alias0_[device]].name;
      } else if (a == device_rebirth_alias(device)) {
        m.name = std::string(kDeviceRebirthMetric);
      }
      if (m.name.empty()) {
        error = "unknown metric alias " + std::to_string(a);
        return std::nullopt;
      }
    }
    const std::string_view rebirth = device == schema_.devices.size() ? kRebirthMetric : kDeviceRebirthMetric;
    if (m.name == rebirth) {
      if (const auto* b = std::get_if<bool>(&m.value)) cmd.rebirth = cmd.rebirth || *b;
      continue;
    }
    cmd.metrics.push_back(std::move(m));
  }
  return cmd;
}

std::vector<std::string> EdgeNode::command_topics() const {
  return {make_topic(MessageType::kNCmd, group_, node_),
          std::string(kNamespace) + "/" + group_ + "/" + std::string(to_string(MessageType::kDCmd)) + "/" + node_ +
              "/+"};
}

}  // namespace hbeam::sparkplug
