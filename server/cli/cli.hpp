#pragma once
// The wikaf command line: one executable, subcommands. Each subcommand lives in server/cli_*.cpp
// and has the signature int(int argc, char** argv) with argv[0] = the subcommand's name.
#include <string>
#include <vector>

namespace wikaf::app {

struct Subcommand {
  const char* name;
  const char* summary;
  int (*run)(int argc, char** argv);
};

/// All subcommands, in the order `wikaf --help` lists them.
const std::vector<Subcommand>& subcommands();

/// Dispatches argv to a subcommand; prints help for --help, no arguments or an unknown name.
int run_cli(int argc, char** argv);

}  // namespace wikaf::app
