// wikaf rules check [DIR]: loads a rule base (parse errors with file and line) and runs its
// scenario tests (DIR/tests/*.json). Exit 0 only when it loads and every scenario passes.
#include <cstdio>

#include "server/cli_args.hpp"
#include "server/prefilters.hpp"
#ifdef WIKAF_HAVE_CLIPS
#include "server/rules_check.hpp"
#endif

namespace wikaf::app {

static const char* kRulesHelp =
    "usage: wikaf rules check [DIR] [--verbose]\n"
    "Loads the knowledge base in DIR (default: $WIKAF_RULES_DIR or the built-in rules), reports parse\n"
    "errors with file and line, and runs its scenario tests (DIR/tests/*.json: epochs in, expected\n"
    "verdicts out). Exit status 0 when it loads and every scenario passes, 1 otherwise.\n";

int cmd_rules(int argc, char** argv) {
  Args args(argc, argv, {}, {"verbose", "help"});
  if (args.flag("help")) {
    std::fputs(kRulesHelp, stdout);
    return 0;
  }
  if (args.error() || args.positional().empty() || args.positional()[0] != "check" || args.positional().size() > 2) {
    std::fprintf(stderr, "wikaf rules: %s\n%s", args.error() ? args.error()->c_str() : "expected 'check [DIR]'",
                 kRulesHelp);
    return 2;
  }
#ifdef WIKAF_HAVE_CLIPS
  const std::string dir = args.positional().size() == 2 ? args.positional()[1] : default_rules_dir();
  const RuleCheckReport report = check_rule_base(dir);
  std::fputs(report.to_text(args.flag("verbose")).c_str(), stdout);
  return report.ok() ? 0 : 1;
#else
  std::fprintf(stderr, "wikaf rules: the CLIPS knowledge base is not part of this build\n");
  return 1;
#endif
}

}  // namespace wikaf::app
