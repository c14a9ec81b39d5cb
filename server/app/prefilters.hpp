#pragma once
// Choosing a prefilter by name at the boundary: "pass-through" or "clips" (the knowledge base in a
// rules directory; default: the built-in rules).
#include <cstdint>
#include <memory>
#include <string>

#include "engine/prefilter.hpp"
#include "engine/state.hpp"

namespace wikaf::app {

/// "clips" when the knowledge base is built in, else "pass-through".
std::string default_prefilter_name();

/// The built-in rules directory: $WIKAF_RULES_DIR, else the installed or source rules/.
std::string default_rules_dir();

/// Makes a prefilter; on failure returns null and says why in error (e.g. a rule file's parse
/// error with file and line).
std::shared_ptr<const engine::Prefilter> make_prefilter(const std::string& name, const std::string& rules_dir,
                                                        std::string& error);

/// CLIPS environments alive in this process, all rule bases (0 without the knowledge base).
std::uint64_t knowledge_base_environments();

/// "causal" / "b" or "circular" / "a".
bool parse_motion_model(const std::string& text, engine::MotionModelKind& out, std::string& error);

}  // namespace wikaf::app
