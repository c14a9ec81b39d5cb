// wikaf: the one executable. main() only dispatches to the subcommands (server/cli*.cpp).
#include "server/cli/cli.hpp"

int main(int argc, char** argv) { return wikaf::app::run_cli(argc, argv); }
