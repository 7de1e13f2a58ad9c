// The smallest useful device plugin: a "greeter" that answers an instruction after a delay on
// the cell's clock and emits an event, written against the cellvisor SDK only.
#include <cellvisor/plugin.hpp>

#include <map>
#include <memory>
#include <vector>

class Greeter final : public cellvisor::Device {
 public:
  // First, what a greeter accepts in the cell file: the loader checks every device's settings
  // against this before configure() and fills in the defaults.
  static cellvisor::Json settings_schema() {
    return {{"type", "object"},
            {"properties",
             {{"delay_s",
               {{"type", "number"},
                {"minimum", 0},
                {"maximum", 3600},
                {"default", 0.5},
                {"description", "how long a greeting takes, in seconds"}}}}}};
  }

  // What every greeter accepts, before one is configured.
  static std::vector<cellvisor::InstructionSpec> instructions() {
    return {{"greet",
             "Greets someone after delay_s seconds",
             {{"type", "object"},
              {"required", {"name"}},
              {"properties", {{"name", {{"type", "string"}}}}},
              {"additionalProperties", false}}}};
  }

  void configure(const cellvisor::Json& config, cellvisor::DeviceContext& ctx) override {
    ctx_ = &ctx;
    delay_s_ = config.at("delay_s").get<double>();  // there, and a number from 0 to 3600
  }

  cellvisor::DeviceDescription describe() const override {
    cellvisor::DeviceDescription d;
    d.type = "greeter";
    d.instructions = instructions();
    d.events.push_back({"greeted", "Someone was greeted"});
    return d;
  }

  void execute(cellvisor::Instruction instruction, cellvisor::Completion done) override {
    auto timer = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
    const auto id = instruction.id;
    const std::string name = instruction.args.at("name");
    timer->start_after(cellvisor::from_seconds(delay_s_), [this, id, name] {
      auto node = pending_.extract(id);
      if (node.empty()) return;
      ctx_->emit("greeted", {{"name", name}});
      node.mapped().done(cellvisor::Outcome::success({{"greeting", "hello, " + name}}));
    });
    pending_[id] = {std::move(done), std::move(timer)};
  }

  void cancel(cellvisor::InstructionId id) override {
    auto node = pending_.extract(id);
    if (!node.empty()) node.mapped().done(cellvisor::Outcome::failure("cancelled", "greeting cancelled"));
  }

  void emergency_stop() override {
    auto pending = std::move(pending_);
    pending_.clear();
    for (auto& [id, p] : pending) p.done(cellvisor::Outcome::failure("emergency_stop", "stopped"));
  }

 private:
  struct Pending {
    cellvisor::Completion done;
    std::unique_ptr<cellvisor::Timer> timer;
  };
  cellvisor::DeviceContext* ctx_ = nullptr;
  double delay_s_ = 0.5;
  std::map<cellvisor::InstructionId, Pending> pending_;
};

CELLVISOR_PLUGIN("hello", "1.0.0", CELLVISOR_DEVICE_TYPE("greeter", Greeter))
