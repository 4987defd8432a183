#pragma once
// A controller driven by a lambda, for hand-built test cases.

#include <functional>
#include <string>
#include <utility>

#include "hbeam/sim/controller.hpp"

namespace hbeam::sim::testing {

class ScriptedController final : public Controller {
 public:
  using Script = std::function<void(const CellParams&, const Job&, const CellState&, Actions&)>;
  explicit ScriptedController(Script script) : script_(std::move(script)) {}
  std::string name() const override { return "scripted"; }
  void reset(const CellParams&, const Job&, const CellState&) override {}
  void decide(const CellParams& p, const Job& j, const CellState& s, Actions& a) noexcept override {
    script_(p, j, s, a);
  }

 private:
  Script script_;
};

inline Job make_job(std::initializer_list<Plate> plates) {
  Job job;
  for (const auto& p : plates) job.push_back(p);
  return job;
}

}  // namespace hbeam::sim::testing
