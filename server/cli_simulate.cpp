#include <cstdio>
namespace wikaf::app {
int cmd_simulate(int, char**) { std::fprintf(stderr, "wikaf simulate: not built yet\n"); return 1; }
int cmd_eval(int, char**) { std::fprintf(stderr, "wikaf eval: not built yet\n"); return 1; }
}  // namespace wikaf::app
