// wikaf eval LOG...: recorded smartphone walks (GetSensorData logs) through the engine.
#include <cstdio>

#include "server/cli_args.hpp"

namespace wikaf::app {

int cmd_eval_logs(const std::vector<std::string>& logs, Args& /*args*/) {
  std::fprintf(stderr, "wikaf eval: recorded logs (%zu given) need the log importer, which is not part of this build\n",
               logs.size());
  return 1;
}

}  // namespace wikaf::app
