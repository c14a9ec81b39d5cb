#include "server/app/prefilters.hpp"

#include <cstdlib>
#include <filesystem>
#include <system_error>

#ifdef WIKAF_HAVE_CLIPS
#include "engine/clips/clips_prefilter.hpp"
#endif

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
  // Installed: <prefix>/bin/wikaf next to <prefix>/share/wikaf/rules.
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const std::filesystem::path installed = exe.parent_path().parent_path() / "share" / "wikaf" / "rules";
    if (std::filesystem::is_directory(installed, ec)) return installed.string();
  }
  return WIKAF_SOURCE_RULES_DIR;  // running from the build tree
}

std::shared_ptr<const engine::Prefilter> make_prefilter(const std::string& name, const std::string& rules_dir,
                                                        std::string& error) {
  if (name == "pass-through" || name == "none") return std::make_shared<engine::PassThroughPrefilter>();
  if (name == "clips") {
#ifdef WIKAF_HAVE_CLIPS
    const std::string dir = rules_dir.empty() ? default_rules_dir() : rules_dir;
    clips::LoadResult r = clips::ClipsPrefilter::load(dir);
    if (!r.ok()) {
      error = "the knowledge base in '" + dir + "' does not load:\n" + r.error_text();
      return nullptr;
    }
    return r.prefilter;
#else
    (void)rules_dir;
    error = "the CLIPS knowledge base is not part of this build (configure with -DWIKAF_WITH_CLIPS=ON)";
    return nullptr;
#endif
  }
  error = "unknown prefilter '" + name + "' (pass-through or clips)";
  return nullptr;
}

std::uint64_t knowledge_base_environments() {
#ifdef WIKAF_HAVE_CLIPS
  return clips::ClipsPrefilter::live_environments();
#else
  return 0;
#endif
}

bool parse_motion_model(const std::string& text, engine::MotionModelKind& out, std::string& error) {
  if (text == "causal" || text == "b") return out = engine::MotionModelKind::causal, true;
  if (text == "circular" || text == "a") return out = engine::MotionModelKind::circular, true;
  error = "unknown motion model '" + text + "' (causal or circular)";
  return false;
}

}  // namespace wikaf::app
