#include "server/prefilters.hpp"

#include <cstdlib>
#include <filesystem>

namespace wikaf::app {

std::string default_prefilter_name() {
#ifdef WIKAF_HAVE_CLIPS
  return "clips";
#else
  return "pass-through";
#endif
}

std::string default_rules_dir() {
  if (const char* env = std::getenv("WIKAF_RULES_DIR"); env && *env) return env;
  return WIKAF_SOURCE_RULES_DIR;
}

std::shared_ptr<const engine::Prefilter> make_prefilter(const std::string& name, const std::string& rules_dir,
                                                        std::string& error) {
  if (name == "pass-through" || name == "none") return std::make_shared<engine::PassThroughPrefilter>();
  if (name == "clips") {
    (void)rules_dir;
    error = "the CLIPS knowledge base is not part of this build";
    return nullptr;
  }
  error = "unknown prefilter '" + name + "' (pass-through or clips)";
  return nullptr;
}

bool parse_motion_model(const std::string& text, engine::MotionModelKind& out, std::string& error) {
  if (text == "causal" || text == "b") return out = engine::MotionModelKind::causal, true;
  if (text == "circular" || text == "a") return out = engine::MotionModelKind::circular, true;
  error = "unknown motion model '" + text + "' (causal or circular)";
  return false;
}

}  // namespace wikaf::app
