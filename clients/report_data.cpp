#include "report_data.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string_view>

#include "cli_args.hpp"

namespace hbeam::report {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  std::istringstream in(line);
  while (std::getline(in, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

std::string trimmed(std::string s) {
  while (!s.empty() && (s.back() == '\r' || s.back() == ' ')) s.pop_back();
  while (!s.empty() && s.front() == ' ') s.erase(s.begin());
  return s;
}

// A whole number from a JSON value, or a LogError naming the file and the key.
std::int64_t json_whole(const nlohmann::json& j, const char* key, const std::filesystem::path& path) {
  const auto& v = j.at(key);
  if (!v.is_number_integer()) throw LogError(path.string() + ": \"" + key + "\" is not a whole number");
  return v.get<std::int64_t>();
}

void read_json_summary(TrainingLog& log) {
  std::ifstream in(log.json_path);
  if (!in) throw LogError("cannot read " + log.json_path.string());
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw LogError(log.json_path.string() + ": not JSON (" + e.what() + ")");
  }
  if (!j.is_object()) throw LogError(log.json_path.string() + ": not a JSON object");
  for (const char* key : {"algo", "argv", "seed", "env_steps", "iterations", "wall_seconds"}) {
    if (!j.contains(key)) throw LogError(log.json_path.string() + ": no key \"" + key + "\"");
  }
  if (!j["algo"].is_string()) throw LogError(log.json_path.string() + ": \"algo\" is not a string");
  log.algo = j["algo"].get<std::string>();
  if (!j["argv"].is_array()) throw LogError(log.json_path.string() + ": \"argv\" is not an array");
  std::vector<std::string> argv;
  for (const auto& word : j["argv"]) {
    if (!word.is_string()) throw LogError(log.json_path.string() + ": \"argv\" holds a non-string");
    argv.push_back(word.get<std::string>());
  }
  log.command = shell_join(argv);
  if (!j["seed"].is_number_unsigned())
    throw LogError(log.json_path.string() + ": \"seed\" is not a whole number");
  log.seed = j["seed"].get<std::uint64_t>();
  log.env_steps = json_whole(j, "env_steps", log.json_path);
  log.iterations = json_whole(j, "iterations", log.json_path);
  if (!j["wall_seconds"].is_number())
    throw LogError(log.json_path.string() + ": \"wall_seconds\" is not a number");
  log.wall_seconds = j["wall_seconds"].get<double>();
  log.wall_estimated = false;
  if (j.contains("threads")) log.threads = json_whole(j, "threads", log.json_path);
  if (j.contains("finished")) {
    if (!j["finished"].is_boolean()) throw LogError(log.json_path.string() + ": \"finished\" is not true or false");
    log.finished = j["finished"].get<bool>();
  }
  if (j.contains("plates")) {
    const auto& p = j["plates"];
    if (!p.is_array() || p.size() != 2 || !p[0].is_number_integer() || !p[1].is_number_integer())
      throw LogError(log.json_path.string() + ": \"plates\" is not [A, B]");
    log.plates = std::to_string(p[0].get<long long>()) + "-" + std::to_string(p[1].get<long long>());
  }
}

}  // namespace

CsvTable CsvTable::read(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw LogError("cannot read " + path.string());
  CsvTable t;
  t.path_ = path;
  std::string line;
  if (!std::getline(in, line)) throw LogError(path.string() + ": empty file (no header line)");
  for (auto& name : split_csv_line(line)) t.names_.push_back(trimmed(name));
  t.columns_.resize(t.names_.size());
  std::size_t line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (trimmed(line).empty()) continue;
    const auto fields = split_csv_line(line);
    if (fields.size() != t.names_.size()) {
      throw LogError(path.string() + ":" + std::to_string(line_no) + ": " + std::to_string(fields.size()) +
                     " fields, the header has " + std::to_string(t.names_.size()));
    }
    for (std::size_t c = 0; c < fields.size(); ++c) {
      const std::string field = trimmed(fields[c]);
      double value = kNaN;
      if (!field.empty()) {
        char* end = nullptr;
        value = std::strtod(field.c_str(), &end);
        if (end != field.c_str() + field.size()) {
          throw LogError(path.string() + ":" + std::to_string(line_no) + ": column '" + t.names_[c] +
                         "' holds '" + field + "', not a number");
        }
      }
      t.columns_[c].push_back(value);
    }
    ++t.rows_;
  }
  return t;
}

bool CsvTable::has(const std::string& name) const noexcept {
  return std::find(names_.begin(), names_.end(), name) != names_.end();
}

const std::vector<double>& CsvTable::column(const std::string& name) const {
  const auto it = std::find(names_.begin(), names_.end(), name);
  if (it == names_.end()) throw LogError(path_.string() + " has no column '" + name + "'");
  return columns_[static_cast<std::size_t>(it - names_.begin())];
}

double estimated_wall_seconds(const std::vector<double>& env_steps, const std::vector<double>& steps_per_second) {
  double total = 0.0;
  double previous = 0.0;
  for (std::size_t i = 0; i < env_steps.size() && i < steps_per_second.size(); ++i) {
    const double steps = env_steps[i] - previous;
    if (std::isfinite(env_steps[i])) previous = env_steps[i];
    const double rate = steps_per_second[i];
    if (std::isfinite(steps) && steps > 0.0 && std::isfinite(rate) && rate > 0.0) total += steps / rate;
  }
  return total;
}

std::vector<double> moving_average(const std::vector<double>& values, const std::vector<double>& weights,
                                   std::size_t window) {
  std::vector<double> out(values.size(), kNaN);
  window = std::max<std::size_t>(window, 1);
  for (std::size_t i = 0; i < values.size(); ++i) {
    double sum = 0.0;
    double total = 0.0;
    for (std::size_t k = i + 1 > window ? i + 1 - window : 0; k <= i; ++k) {
      const double w = k < weights.size() ? weights[k] : 1.0;
      if (!std::isfinite(values[k]) || !std::isfinite(w) || w <= 0.0) continue;
      sum += w * values[k];
      total += w;
    }
    if (total > 0.0) out[i] = sum / total;
  }
  return out;
}

double reduction_percent(double reference, double value) noexcept {
  if (!std::isfinite(reference) || !std::isfinite(value) || reference == 0.0) return kNaN;
  return 100.0 * (reference - value) / reference;
}

std::string shell_quote(const std::string& word) {
  const bool bare = !word.empty() && std::all_of(word.begin(), word.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) != 0 || std::string_view("-_./=:,+@%").find(c) !=
                                                                     std::string_view::npos;
  });
  if (bare) return word;
  std::string out = "'";
  for (char c : word) {
    if (c == '\'') {
      out += "'\\''";
    } else {
      out += c;
    }
  }
  return out + "'";
}

std::string shell_join(const std::vector<std::string>& words) {
  std::string out;
  for (const auto& word : words) {
    if (!out.empty()) out += ' ';
    out += shell_quote(word);
  }
  return out;
}

TrainingLog read_training_log(const std::filesystem::path& model_path) {
  TrainingLog log;
  log.csv_path = model_path.string() + ".csv";
  log.groups_path = model_path.string() + ".groups.csv";
  log.json_path = model_path.string() + ".json";
  log.has_json = std::filesystem::exists(log.json_path);
  if (log.has_json) read_json_summary(log);

  log.has_csv = std::filesystem::exists(log.csv_path);
  if (log.has_csv) {
    const CsvTable csv = CsvTable::read(log.csv_path);
    const auto& iteration = csv.column("iteration");
    const auto& env_steps = csv.column("env_steps");
    (void)csv.column("mean_episode_reward");
    if (!log.has_json && csv.rows() > 0) {
      log.iterations = static_cast<std::int64_t>(iteration.back());
      log.env_steps = static_cast<std::int64_t>(env_steps.back());
      log.wall_seconds = estimated_wall_seconds(env_steps, csv.column("steps_per_second"));
      log.wall_estimated = true;
    }
    if (csv.has("imitation")) {
      std::int64_t n = 0;
      for (double flag : csv.column("imitation")) n += flag == 1.0 ? 1 : 0;
      log.imitation_iterations = n;
    }
    // Optional: a run without validation has no such column.
    if (csv.has("eval_makespan_over_lb")) {
      const auto& eval = csv.column("eval_makespan_over_lb");
      for (std::size_t i = 0; i < csv.rows(); ++i) {
        if (std::isfinite(eval[i]) && std::isfinite(env_steps[i])) log.validation.push_back({env_steps[i], eval[i]});
      }
    }
  }

  if (std::filesystem::exists(log.groups_path)) {
    const CsvTable groups = CsvTable::read(log.groups_path);
    const auto& steps = groups.column("env_steps");
    const auto& plates = groups.column("plates");
    const auto& episodes = groups.column("episodes");
    const auto& reward = groups.column("mean_episode_reward");
    for (std::size_t i = 0; i < groups.rows(); ++i) {
      if (!std::isfinite(plates[i]) || plates[i] < 0.0) {
        throw LogError(groups.path().string() + ": row " + std::to_string(i + 2) + " has no plate count");
      }
      log.groups.push_back({steps[i], static_cast<std::size_t>(plates[i]), episodes[i], reward[i]});
    }
  }
  return log;
}

ModelSpec parse_model_spec(const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == text.size()) {
    throw cli::ArgError("--model takes NAME=PATH, e.g. mappo=models/mappo.hbm (got '" + text + "')");
  }
  ModelSpec spec{text.substr(0, eq), text.substr(eq + 1)};
  const bool ok = std::all_of(spec.name.begin(), spec.name.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) != 0 || c == '-' || c == '_';
  });
  if (!ok) {
    throw cli::ArgError("--model NAME may hold only letters, digits, '-' and '_' (got '" + spec.name + "')");
  }
  if (spec.name == "fixed" || spec.name == "planner") {
    throw cli::ArgError("--model NAME '" + spec.name + "' is taken by a rule scheduler");
  }
  return spec;
}

std::string display_name(const std::string& name) {
  if (name == "rmappo") return "rMAPPO";
  if (name == "mappo") return "MAPPO";
  if (name == "maddpg") return "MADDPG";
  if (name == "masac") return "MASAC";
  if (name == "rmappo_ppo") return "rMAPPO (PPO only)";
  return name;
}

}  // namespace hbeam::report
