#pragma once
// The subcommands' argument parsing, over CLI11: every --help lists the options with their
// defaults; a usage error (an unknown option, a missing or malformed value) prints its message,
// which names the option, and exits with status 2.
#include <CLI/CLI.hpp>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>

namespace wikaf::app {

/// Settings every subcommand's parser shares: an option given twice takes its last value, and the
/// default value of every option (the variable's value when it is added) is shown in --help.
inline void configure_parser(CLI::App& app) {
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast)->always_capture_default();
  app.get_formatter()->column_width(34);
}

/// Parses argv (argv[0] is the subcommand's name, "wikaf NAME" is app's name). Returns nullopt to go
/// on, 0 after --help (printed to stdout), 2 after a usage error (printed to stderr).
inline std::optional<int> parse_arguments(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::fputs(app.help().c_str(), stdout);
    return 0;
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "%s: %s\nRun '%s --help' for the options.\n", app.get_name().c_str(), e.what(),
                 app.get_name().c_str());
    return 2;
  }
  return std::nullopt;
}

/// An integer in base 10 with nothing after it (CLI11's own conversion would also read 0x10 and
/// octal 010); the text is rewritten as the plain number.
inline const CLI::Validator kDecimalInteger(
    [](std::string& text) -> std::string {
      char* end = nullptr;
      errno = 0;
      const long long v = std::strtoll(text.c_str(), &end, 10);
      if (text.empty() || *end || errno == ERANGE) return "must be an integer (got '" + text + "')";
      text = std::to_string(v);
      return "";
    },
    "");

}  // namespace wikaf::app
