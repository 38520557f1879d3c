// The subcommands of `ddepth`, one file each (tools/cmd_*.cpp). Each registers its options on a
// CLI11 subcommand and returns the function that runs it.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <string>

namespace dd::tools {

using Command = std::function<int()>;

Command add_synth(CLI::App& app);
Command add_train(CLI::App& app);
Command add_eval(CLI::App& app);
Command add_infer(CLI::App& app);
Command add_demo(CLI::App& app);

// A CLI11 check that an integer option is at least `lowest`, with a message that says so
// ("must be >= 1, got 0") rather than CLI11's range of doubles.
inline CLI::Validator at_least(int64_t lowest) {
  return CLI::Validator(
      [lowest](std::string& value) -> std::string {
        int64_t v = 0;
        if (!CLI::detail::lexical_cast(value, v)) return "must be an integer, got " + value;
        if (v < lowest) return "must be >= " + std::to_string(lowest) + ", got " + value;
        return "";
      },
      lowest == 0   ? "NONNEGATIVE"
      : lowest == 1 ? "POSITIVE"
                    : ">=" + std::to_string(lowest));  // as CLI11's own checks name themselves
}

}  // namespace dd::tools
