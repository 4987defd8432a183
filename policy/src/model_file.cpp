#include "hbeam/policy/model_file.hpp"

#include <array>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>
#include <system_error>

namespace hbeam::policy {

namespace {

constexpr std::uint32_t kKindActor = 1;
constexpr std::uint32_t kKindCritic = 2;
constexpr std::size_t kHeaderSize = 32;
constexpr std::size_t kTrailerSize = 4;
constexpr std::uintmax_t kMaxFileSize = std::uintmax_t{1} << 30;

constexpr std::array<std::uint32_t, 256> make_crc_table() {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1U) != 0 ? 0xEDB88320U ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<std::uint32_t, 256> kCrcTable = make_crc_table();

std::string hex32(std::uint32_t v) {
  char buf[11];
  std::snprintf(buf, sizeof buf, "0x%08x", v);
  return buf;
}

// ---------------------------------------------------------------------------- writer

class Writer {
 public:
  void u8(std::uint8_t v) { bytes_.push_back(v); }
  void u32(std::uint32_t v) {
    for (int i = 0; i < 4; ++i) bytes_.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
  }
  void u64(std::uint64_t v) {
    for (int i = 0; i < 8; ++i) bytes_.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
  }
  void f32(float v) { u32(std::bit_cast<std::uint32_t>(v)); }
  void f64(double v) { u64(std::bit_cast<std::uint64_t>(v)); }
  void dim(Index v) { u32(static_cast<std::uint32_t>(v)); }
  void raw(const char* p, std::size_t n) {
    for (std::size_t i = 0; i < n; ++i) bytes_.push_back(static_cast<std::uint8_t>(p[i]));
  }
  void patch_u64(std::size_t at, std::uint64_t v) {
    for (std::size_t i = 0; i < 8; ++i) bytes_[at + i] = static_cast<std::uint8_t>(v >> (8 * i));
  }
  [[nodiscard]] std::size_t size() const noexcept { return bytes_.size(); }
  [[nodiscard]] std::vector<std::uint8_t>& bytes() noexcept { return bytes_; }

 private:
  std::vector<std::uint8_t> bytes_;
};

// ---------------------------------------------------------------------------- reader

class Reader {
 public:
  Reader(std::span<const std::uint8_t> bytes, std::size_t end) : bytes_(bytes), end_(end) {}
  void set_context(std::string context) { context_ = std::move(context); }
  [[noreturn]] void fail(const std::string& what) const {
    throw ModelError(context_.empty() ? what : context_ + ": " + what);
  }
  std::span<const std::uint8_t> take(std::size_t n, const char* what) {
    if (n > end_ - pos_) {
      fail(std::string("unexpected end of data while reading ") + what + " (offset " +
           std::to_string(pos_) + ")");
    }
    auto s = bytes_.subspan(pos_, n);
    pos_ += n;
    return s;
  }
  std::uint8_t u8(const char* what) { return take(1, what)[0]; }
  std::uint32_t u32(const char* what) {
    const auto s = take(4, what);
    std::uint32_t v = 0;
    for (std::size_t i = 0; i < 4; ++i) v |= static_cast<std::uint32_t>(s[i]) << (8 * i);
    return v;
  }
  std::uint64_t u64(const char* what) {
    const auto s = take(8, what);
    std::uint64_t v = 0;
    for (std::size_t i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(s[i]) << (8 * i);
    return v;
  }
  double f64(const char* what) {
    const double v = std::bit_cast<double>(u64(what));
    if (!std::isfinite(v)) fail(std::string("non-finite ") + what);
    return v;
  }
  bool flag(const char* what) {
    const std::uint8_t v = u8(what);
    if (v > 1) fail(std::string("bad ") + what + " flag " + std::to_string(v) + " (must be 0 or 1)");
    return v == 1;
  }
  Index dim(const char* what) {
    const std::uint32_t v = u32(what);
    if (v == 0 || v > static_cast<std::uint32_t>(kMaxDim)) {
      fail(std::string(what) + " " + std::to_string(v) + " out of range [1, " +
           std::to_string(kMaxDim) + "]");
    }
    return static_cast<Index>(v);
  }
  [[nodiscard]] std::size_t pos() const noexcept { return pos_; }
  [[nodiscard]] std::size_t remaining() const noexcept { return end_ - pos_; }
  void seek(std::size_t pos) noexcept { pos_ = pos; }

 private:
  std::span<const std::uint8_t> bytes_;
  std::size_t end_;
  std::size_t pos_ = 0;
  std::string context_;
};

// ---------------------------------------------------------------------------- records

template <typename Config>
Index parameter_count_of(const Config& config);

template <>
Index parameter_count_of(const ActorConfig& config) {
  const Trunk<float> trunk(config.trunk);
  const GaussianHead<float> head(config.trunk.rnn_hidden, config.action_dim, 0.0, -1.0, 1.0);
  return trunk.parameter_count() + head.parameter_count();
}

template <>
Index parameter_count_of(const CriticConfig& config) {
  const Trunk<float> trunk(config.trunk);
  const ValueHead<float> head(config.trunk.rnn_hidden, config.value_count);
  return trunk.parameter_count() + head.parameter_count();
}

void check_name(const std::string& name, const std::string& where) {
  if (name.empty() || name.size() > kMaxNameLength) {
    throw ModelError(where + ": name must have 1.." + std::to_string(kMaxNameLength) +
                     " characters");
  }
}

void check_stats(const RunningMeanStd& stats, Index input_dim, const std::string& where) {
  if (stats.dim() != input_dim) {
    throw ModelError(where + ": input statistics have " + std::to_string(stats.dim()) +
                     " features, input_dim is " + std::to_string(input_dim));
  }
  if (!std::isfinite(stats.count()) || !stats.mean().allFinite() || !stats.var().allFinite()) {
    throw ModelError(where + ": non-finite input statistics");
  }
}

void check_parameters(const std::vector<float>& params, Index expected, const std::string& where) {
  if (static_cast<Index>(params.size()) != expected) {
    throw ModelError(where + ": parameter count " + std::to_string(params.size()) +
                     " does not match the network shapes (expected " + std::to_string(expected) +
                     ")");
  }
  for (std::size_t i = 0; i < params.size(); ++i) {
    if (!std::isfinite(params[i])) {
      throw ModelError(where + ": non-finite parameter at index " + std::to_string(i));
    }
  }
}

template <typename Config>
Index checked_count(const Config& config, const std::string& where) {
  try {
    validate(config);
    return parameter_count_of(config);
  } catch (const std::invalid_argument& e) {
    throw ModelError(where + ": " + e.what());
  }
}

void write_trunk(Writer& w, const TrunkConfig& t) {
  w.dim(t.input_dim);
  w.u32(static_cast<std::uint32_t>(t.hidden.size()));
  for (const Index h : t.hidden) w.dim(h);
  w.u8(t.layer_norm ? 1 : 0);
  w.u8(static_cast<std::uint8_t>(t.activation));
  w.u8(t.recurrent ? 1 : 0);
  w.u8(0);
  w.dim(t.rnn_hidden);
  w.f64(t.input_std_floor);
}

TrunkConfig read_trunk(Reader& r, std::uint32_t version) {
  TrunkConfig t;
  t.input_dim = r.dim("input_dim");
  const std::uint32_t layers = r.u32("layer count");
  if (layers == 0 || layers > static_cast<std::uint32_t>(kMaxLayers)) {
    r.fail("layer count " + std::to_string(layers) + " out of range [1, " +
           std::to_string(kMaxLayers) + "]");
  }
  t.hidden.clear();
  for (std::uint32_t i = 0; i < layers; ++i) t.hidden.push_back(r.dim("hidden width"));
  t.layer_norm = r.flag("layer_norm");
  const std::uint8_t act = r.u8("activation");
  if (act > 1) r.fail("unknown activation code " + std::to_string(act));
  t.activation = static_cast<Activation>(act);
  t.recurrent = r.flag("recurrent");
  if (r.u8("reserved byte") != 0) r.fail("reserved byte must be 0");
  t.rnn_hidden = r.dim("rnn_hidden");
  if (version >= 3) {
    t.input_std_floor = r.f64("input_std_floor");
    if (t.input_std_floor < 0.0 || t.input_std_floor > kMaxInputStdFloor) {
      r.fail("input_std_floor " + std::to_string(t.input_std_floor) + " out of range [0, 1e6]");
    }
  }
  return t;
}

void write_stats(Writer& w, const RunningMeanStd& s) {
  w.f64(s.count());
  for (Index i = 0; i < s.dim(); ++i) w.f64(s.mean()(i));
  for (Index i = 0; i < s.dim(); ++i) w.f64(s.var()(i));
}

RunningMeanStd read_stats(Reader& r, Index dim) {
  const double count = r.f64("input statistics count");
  Eigen::VectorXd mean(dim);
  Eigen::VectorXd var(dim);
  for (Index i = 0; i < dim; ++i) mean(i) = r.f64("input statistics mean");
  for (Index i = 0; i < dim; ++i) var(i) = r.f64("input statistics variance");
  if (count < 0.0) r.fail("negative input statistics count");
  if ((var.array() < 0.0).any()) r.fail("negative input statistics variance");
  RunningMeanStd stats(dim);
  stats.set_state(count, mean, var);
  return stats;
}

void write_parameters(Writer& w, const std::vector<float>& params) {
  w.u64(params.size());
  for (const float p : params) w.f32(p);
}

std::vector<float> read_parameters(Reader& r, Index expected) {
  const std::uint64_t count = r.u64("parameter count");
  if (count != static_cast<std::uint64_t>(expected)) {
    r.fail("parameter count " + std::to_string(count) +
           " does not match the network shapes (expected " + std::to_string(expected) + ")");
  }
  std::vector<float> params(static_cast<std::size_t>(count));
  for (std::size_t i = 0; i < params.size(); ++i) {
    params[i] = std::bit_cast<float>(r.u32("parameters"));
    if (!std::isfinite(params[i])) r.fail("non-finite parameter at index " + std::to_string(i));
  }
  return params;
}

void write_name(Writer& w, const std::string& name) {
  w.u32(static_cast<std::uint32_t>(name.size()));
  w.raw(name.data(), name.size());
}

std::string read_name(Reader& r) {
  const std::uint32_t len = r.u32("name length");
  if (len == 0 || len > kMaxNameLength) {
    r.fail("name length " + std::to_string(len) + " out of range [1, " +
           std::to_string(kMaxNameLength) + "]");
  }
  const auto s = r.take(len, "name");
  std::string name(s.begin(), s.end());
  for (const char c : name) {
    if (c < 0x20 || c > 0x7e) r.fail("name contains a non-printable byte");
  }
  return name;
}

void validate_value_norm(const ValueNormState& s, const std::string& where) {
  try {
    const ValueNorm check(s);
    (void)check;
  } catch (const std::invalid_argument& e) {
    throw ModelError(where + ": " + e.what());
  }
}

}  // namespace

std::uint32_t crc32(std::span<const std::uint8_t> bytes) noexcept {
  std::uint32_t c = 0xFFFFFFFFU;
  for (const std::uint8_t b : bytes) c = kCrcTable[(c ^ b) & 0xFFU] ^ (c >> 8);
  return c ^ 0xFFFFFFFFU;
}

// ---------------------------------------------------------------------------- record helpers

template <typename T>
ActorRecord make_actor_record(std::string name, const Actor<T>& actor) {
  ActorRecord rec{std::move(name), actor.config(), actor.input_stats(), {}};
  const auto p = actor.parameters();
  rec.parameters.reserve(p.size());
  for (const T v : p) rec.parameters.push_back(static_cast<float>(v));
  return rec;
}

template <typename T>
Actor<T> make_actor(const ActorRecord& record) {
  const std::string where = "actor '" + record.name + "'";
  const Index expected = checked_count(record.config, where);
  check_parameters(record.parameters, expected, where);
  check_stats(record.input_stats, record.config.trunk.input_dim, where);
  Actor<T> actor(record.config, 0);
  auto p = actor.parameters();
  for (std::size_t i = 0; i < p.size(); ++i) p[i] = static_cast<T>(record.parameters[i]);
  actor.set_input_stats(record.input_stats);
  return actor;
}

template <typename T>
CriticRecord make_critic_record(const Critic<T>& critic, const ValueNorm* value_norm) {
  CriticRecord rec;
  rec.config = critic.config();
  rec.input_stats = critic.input_stats();
  if (value_norm != nullptr) rec.value_norm = value_norm->state();
  const auto p = critic.parameters();
  rec.parameters.reserve(p.size());
  for (const T v : p) rec.parameters.push_back(static_cast<float>(v));
  return rec;
}

template <typename T>
Critic<T> make_critic(const CriticRecord& record) {
  const std::string where = "critic '" + record.name + "'";
  const Index expected = checked_count(record.config, where);
  check_parameters(record.parameters, expected, where);
  check_stats(record.input_stats, record.config.trunk.input_dim, where);
  Critic<T> critic(record.config, 0);
  auto p = critic.parameters();
  for (std::size_t i = 0; i < p.size(); ++i) p[i] = static_cast<T>(record.parameters[i]);
  critic.set_input_stats(record.input_stats);
  return critic;
}

// ---------------------------------------------------------------------------- encode / decode

std::vector<std::uint8_t> serialize_model(const Model& model) {
  if (model.actors.size() > kMaxActors) {
    throw ModelError("model has " + std::to_string(model.actors.size()) + " actors (at most " +
                     std::to_string(kMaxActors) + ")");
  }
  std::set<std::string> names;
  Writer w;
  w.raw(kModelMagic, sizeof kModelMagic);
  w.u32(kModelFormatVersion);
  w.u32(model.obs_layout_version);
  w.u64(0);  // file length, patched below
  w.u32(static_cast<std::uint32_t>(model.actors.size()));
  w.u32(model.critic ? 1U : 0U);
  for (const ActorRecord& a : model.actors) {
    const std::string where = "actor '" + a.name + "'";
    check_name(a.name, where);
    if (!names.insert(a.name).second) throw ModelError("duplicate actor name '" + a.name + "'");
    check_parameters(a.parameters, checked_count(a.config, where), where);
    check_stats(a.input_stats, a.config.trunk.input_dim, where);
    w.u32(kKindActor);
    write_name(w, a.name);
    write_trunk(w, a.config.trunk);
    w.dim(a.config.action_dim);
    w.f64(a.config.log_std_init);
    w.f64(a.config.log_std_min);
    w.f64(a.config.log_std_max);
    w.u32(a.config.squash ? kOutputTanh : kOutputMean);
    write_stats(w, a.input_stats);
    write_parameters(w, a.parameters);
  }
  if (model.critic) {
    const CriticRecord& c = *model.critic;
    const std::string where = "critic '" + c.name + "'";
    check_name(c.name, where);
    check_parameters(c.parameters, checked_count(c.config, where), where);
    check_stats(c.input_stats, c.config.trunk.input_dim, where);
    w.u32(kKindCritic);
    write_name(w, c.name);
    write_trunk(w, c.config.trunk);
    w.dim(c.config.value_count);
    write_stats(w, c.input_stats);
    w.u32(c.value_norm ? 1U : 0U);
    if (c.value_norm) {
      const ValueNormState& v = *c.value_norm;
      validate_value_norm(v, where);
      w.dim(v.config.dim);
      w.f64(v.config.beta);
      w.f64(v.config.epsilon);
      w.u32(v.config.per_element_update ? 1U : 0U);
      for (Index i = 0; i < v.config.dim; ++i) w.f64(v.running_mean(i));
      for (Index i = 0; i < v.config.dim; ++i) w.f64(v.running_mean_sq(i));
      for (Index i = 0; i < v.config.dim; ++i) w.f64(v.debiasing_term(i));
    }
    write_parameters(w, c.parameters);
  }
  w.patch_u64(16, w.size() + kTrailerSize);
  const std::uint32_t crc = crc32(w.bytes());
  w.u32(crc);
  return std::move(w.bytes());
}

Model parse_model(std::span<const std::uint8_t> bytes,
                  std::optional<std::uint32_t> expected_obs_layout) {
  if (bytes.size() < kHeaderSize + kTrailerSize) {
    throw ModelError("file too short: " + std::to_string(bytes.size()) +
                     " bytes, a model file has at least " +
                     std::to_string(kHeaderSize + kTrailerSize));
  }
  if (std::memcmp(bytes.data(), kModelMagic, sizeof kModelMagic) != 0) {
    throw ModelError("bad magic: not an hbeam policy model file");
  }
  Reader header(bytes, kHeaderSize);
  header.seek(sizeof kModelMagic);
  const std::uint32_t version = header.u32("format version");
  if (version < kOldestModelFormatVersion || version > kModelFormatVersion) {
    throw ModelError("unsupported format version " + std::to_string(version) + " (this build reads versions " +
                     std::to_string(kOldestModelFormatVersion) + " to " + std::to_string(kModelFormatVersion) + ")");
  }
  const std::uint32_t obs_layout = header.u32("observation layout version");
  const std::uint64_t length = header.u64("file length");
  if (length != bytes.size()) {
    throw ModelError("file length mismatch: header says " + std::to_string(length) +
                     " bytes, file has " + std::to_string(bytes.size()) +
                     (length > bytes.size() ? " (truncated)" : " (trailing data)"));
  }
  const std::size_t body_end = bytes.size() - kTrailerSize;
  Reader trailer(bytes, bytes.size());
  trailer.seek(body_end);
  const std::uint32_t stored_crc = trailer.u32("checksum");
  const std::uint32_t computed_crc = crc32(bytes.first(body_end));
  if (stored_crc != computed_crc) {
    throw ModelError("checksum mismatch: stored " + hex32(stored_crc) + ", computed " +
                     hex32(computed_crc) + " (file corrupted)");
  }
  if (expected_obs_layout && obs_layout != *expected_obs_layout) {
    throw ModelError("observation layout version " + std::to_string(obs_layout) +
                     " does not match the expected version " +
                     std::to_string(*expected_obs_layout));
  }
  const std::uint32_t actor_count = header.u32("actor count");
  if (actor_count > kMaxActors) {
    throw ModelError("actor count " + std::to_string(actor_count) + " exceeds " +
                     std::to_string(kMaxActors));
  }
  const std::uint32_t flags = header.u32("flags");
  if ((flags & ~1U) != 0) throw ModelError("unknown flags " + hex32(flags));

  Model model;
  model.obs_layout_version = obs_layout;
  Reader r(bytes, body_end);
  r.seek(kHeaderSize);
  std::set<std::string> names;
  for (std::uint32_t k = 0; k < actor_count; ++k) {
    r.set_context("actor #" + std::to_string(k));
    if (const std::uint32_t kind = r.u32("network kind"); kind != kKindActor) {
      r.fail("network kind " + std::to_string(kind) + ", expected an actor (1)");
    }
    ActorRecord a;
    a.name = read_name(r);
    const std::string where = "actor '" + a.name + "'";
    r.set_context(where);
    if (!names.insert(a.name).second) r.fail("duplicate actor name");
    a.config.trunk = read_trunk(r, version);
    a.config.action_dim = r.dim("action_dim");
    a.config.log_std_init = r.f64("log_std_init");
    a.config.log_std_min = r.f64("log_std_min");
    a.config.log_std_max = r.f64("log_std_max");
    if (version >= 2) {
      const std::uint32_t output = r.u32("output");
      if (output != kOutputMean && output != kOutputTanh) {
        r.fail("output " + std::to_string(output) + " is neither the mean (0) nor tanh of it (1)");
      }
      a.config.squash = output == kOutputTanh;
    }
    const Index expected = checked_count(a.config, where);
    a.input_stats = read_stats(r, a.config.trunk.input_dim);
    a.parameters = read_parameters(r, expected);
    model.actors.push_back(std::move(a));
  }
  if ((flags & 1U) != 0) {
    r.set_context("critic");
    if (const std::uint32_t kind = r.u32("network kind"); kind != kKindCritic) {
      r.fail("network kind " + std::to_string(kind) + ", expected the critic (2)");
    }
    CriticRecord c;
    c.name = read_name(r);
    const std::string where = "critic '" + c.name + "'";
    r.set_context(where);
    c.config.trunk = read_trunk(r, version);
    c.config.value_count = r.dim("value_count");
    const Index expected = checked_count(c.config, where);
    c.input_stats = read_stats(r, c.config.trunk.input_dim);
    const std::uint32_t has_norm = r.u32("value-norm flag");
    if (has_norm > 1) r.fail("bad value-norm flag " + std::to_string(has_norm));
    if (has_norm == 1) {
      ValueNormState v;
      v.config.dim = r.dim("value-norm dim");
      v.config.beta = r.f64("value-norm beta");
      v.config.epsilon = r.f64("value-norm epsilon");
      const std::uint32_t per_element = r.u32("value-norm per_element_update");
      if (per_element > 1) r.fail("bad value-norm per_element_update flag");
      v.config.per_element_update = per_element == 1;
      v.running_mean.resize(v.config.dim);
      v.running_mean_sq.resize(v.config.dim);
      v.debiasing_term.resize(v.config.dim);
      for (Index i = 0; i < v.config.dim; ++i) v.running_mean(i) = r.f64("value-norm mean");
      for (Index i = 0; i < v.config.dim; ++i) v.running_mean_sq(i) = r.f64("value-norm mean_sq");
      for (Index i = 0; i < v.config.dim; ++i) v.debiasing_term(i) = r.f64("value-norm debias");
      validate_value_norm(v, where);
      c.value_norm = std::move(v);
    }
    c.parameters = read_parameters(r, expected);
    model.critic = std::move(c);
  }
  if (r.remaining() != 0) {
    throw ModelError(std::to_string(r.remaining()) +
                     " unexpected bytes after the last network (sizes inconsistent)");
  }
  return model;
}

void save_model(const Model& model, const std::filesystem::path& path) {
  const std::vector<std::uint8_t> bytes = serialize_model(model);
  std::filesystem::path tmp = path;
  tmp += ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw ModelError(path.string() + ": cannot open for writing");
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) throw ModelError(path.string() + ": write failed");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw ModelError(path.string() + ": cannot rename the temporary file: " + ec.message());
}

Model load_model(const std::filesystem::path& path,
                 std::optional<std::uint32_t> expected_obs_layout) {
  std::error_code ec;
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) throw ModelError(path.string() + ": cannot read: " + ec.message());
  if (size > kMaxFileSize) throw ModelError(path.string() + ": file larger than 1 GiB");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ModelError(path.string() + ": cannot open for reading");
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
  in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (in.gcount() != static_cast<std::streamsize>(bytes.size())) {
    throw ModelError(path.string() + ": short read");
  }
  try {
    return parse_model(bytes, expected_obs_layout);
  } catch (const ModelError& e) {
    throw ModelError(path.string() + ": " + e.what());
  }
}

template ActorRecord make_actor_record<float>(std::string, const Actor<float>&);
template ActorRecord make_actor_record<double>(std::string, const Actor<double>&);
template Actor<float> make_actor<float>(const ActorRecord&);
template Actor<double> make_actor<double>(const ActorRecord&);
template CriticRecord make_critic_record<float>(const Critic<float>&, const ValueNorm*);
template CriticRecord make_critic_record<double>(const Critic<double>&, const ValueNorm*);
template Critic<float> make_critic<float>(const CriticRecord&);
template Critic<double> make_critic<double>(const CriticRecord&);

}  // namespace hbeam::policy
